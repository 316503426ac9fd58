"""The ``flexteleop`` command line: one entry point, one subcommand per task.

Subcommands import their modules lazily so that ``flexteleop --help`` is instant and a tool
that only needs the model never loads the UI stack.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from rigsim.errors import FlexTeleopError

if TYPE_CHECKING:  # the commands import what they need when they run (a quick --help)
    from rigsim.config import RigConfig


# flexteleop simulate --plant: the keys of controller.offline.simulate.PLANTS (a test keeps them equal;
# named here so that --help imports no plant)
SIMULATE_PLANTS = ("default", "linear", "exact")


def _realtime_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not ask for real-time priority (SCHED_FIFO) and locked memory for the 1 kHz loop "
        "(controller/runtime/scheduling.py)",
    )


def _positive_seconds(text: str) -> float:
    """A time option [s]: a finite number > 0 (else argparse says which)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of seconds > 0")
    return value


def _rig_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", metavar="TOML", default=None, help="rig description (default: assets/rig.toml)")


def _cmd_modes(args: argparse.Namespace) -> int:
    from rigsim.config import load_rig_config
    from rigsim.modal_report import format_modes, modes_report

    report = modes_report(load_rig_config(args.rig))
    print(json.dumps(report) if args.json else format_modes(report))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from controller.benchmarks.suite import run_benchmarks

    return run_benchmarks(
        only=args.only,
        as_json=args.json,
        quick=args.quick,
        out=args.out,
        runtime_seconds=args.runtime_seconds,
        hog=args.hog,
        rig_process=args.rig_process,
    )


def _cmd_zero_dynamics(args: argparse.Namespace) -> int:
    from controller.control.inversion import FlexibleInversion
    from controller.control.weights import RedefinitionWeights, load_default_weights
    from controller.control.zero_dynamics import exact_zero_dynamics, finite_difference_zero_dynamics
    from rigsim.config import load_rig_config

    cfg = load_rig_config(args.rig)
    if args.search:
        return _zero_dynamics_search(cfg, args)
    weights = RedefinitionWeights.from_sequence(args.weights) if args.weights else load_default_weights()
    inv = FlexibleInversion(cfg, weights)
    pose = tuple(args.pose) if args.pose else (0.0, 0.0, 0.0)
    zd = (finite_difference_zero_dynamics if args.method == "fd" else exact_zero_dynamics)(inv, pose)
    result = {**zd.as_dict(), "weights": inv.weights.as_array().tolist(), "pose": list(pose), "method": args.method}
    if args.json:
        print(json.dumps(result))
    else:
        w = result["weights"]
        print(
            f"zero dynamics, weights wp2={w[0]:g} wr2={w[1]:g} wp3={w[2]:g} wr3={w[3]:g}, "
            f"pose a={pose[0]:g} m b={pose[1]:g} m gamma={pose[2]:g} rad ({args.method})"
        )
        for re, im in result["eigenvalues"]:
            print(f"  {re:+12.5f} {im:+12.5f}j  1/s")
        print(
            f"minimum_phase: {str(result['minimum_phase']).lower()}  (max real part {result['max_real_part']:+.5f} 1/s)"
        )
    return 0


def _zero_dynamics_search(cfg: RigConfig, args: argparse.Namespace) -> int:
    from controller.offline.weight_search import search

    def progress(stage: str, fraction: float) -> None:
        if not args.json:
            bar = "#" * int(30 * fraction)
            print(f"\r  {stage:<16} [{bar:<30}] {100 * fraction:5.1f} %", end="", file=sys.stderr, flush=True)

    ranked = search(cfg, step=args.step, progress=progress)
    if not args.json:
        print(file=sys.stderr)
    top = [c.as_dict() for c in ranked[: args.top]]
    if args.json:
        print(json.dumps({"candidates": top, "step": args.step}))
    else:
        print("rank  wp2   wr2   wp3   wr3   worst Re [1/s]  ringing  EE error [mm]  score")
        for i, c in enumerate(top, 1):
            w = c["weights"]
            print(
                f"{i:4d}  {w[0]:4.2f}  {w[1]:4.2f}  {w[2]:4.2f}  {w[3]:4.2f}  {c['worst_max_real_part']:+13.3f}"
                f"  {c['ringing']:7.4f}  {1e3 * c['ee_error_m']:13.3f}  {c['score']:.4f}"
            )
    return 0


def _cmd_scenario(args: argparse.Namespace) -> int:
    from controller.offline.lockstep import progress_bar, run_scenario
    from controller.offline.scenario import load_scenario
    from rigsim.config import load_rig_config

    cfg = load_rig_config(args.rig)
    sc = load_scenario(args.name, rig=cfg)
    progress = progress_bar(sc.name) if args.progress or not args.json else None
    run, result = run_scenario(
        sc,
        cfg,
        inversion=args.inversion,
        avoid=not args.no_avoidance,
        braking=not args.no_braking,
        seed=args.seed,
        progress=progress,
        preset=args.preset,
        feasibility=not args.no_feasibility,
        plant=args.plant,
    )
    if args.plots:
        from controller.offline.plots import write_plots

        label = f"{sc.name} ({args.inversion}{', no avoidance' if args.no_avoidance else ''})"
        result["plots"] = [str(p) for p in write_plots(run, cfg, args.plots, label)]
    result.update({"inversion": args.inversion, "avoidance": not args.no_avoidance, "braking": not args.no_braking,
                   "plant": args.plant})  # fmt: skip
    _print_result(result, args.json)
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from controller.offline.simulate import load_trajectory, simulate
    from rigsim.config import load_rig_config

    cfg = load_rig_config(args.rig)
    traj = load_trajectory(args.actuators)

    def progress(fraction: float) -> None:
        print(f"\r  simulate [{'#' * int(30 * fraction):<30}] {100 * fraction:5.1f} %", end="", file=sys.stderr,
              flush=True)

    result = simulate(traj, cfg, args.plant, args.ideal_servos, args.out, progress if args.progress else None)
    if args.progress:
        print(file=sys.stderr)
    print(json.dumps(result))
    return 0


def _cmd_warmup(args: argparse.Namespace) -> int:
    from controller.offline.warmup import warmup

    return warmup(args.jobs)


def _cmd_up(args: argparse.Namespace) -> int:
    from controller.runtime.up import run_up

    return run_up(args)


def _cmd_rigsim(args: argparse.Namespace) -> int:
    from controller.runtime.rig_node import main_rig
    from controller.wire.bus import BusOptions
    from rigsim.config import load_rig_config

    return main_rig(
        load_rig_config(args.rig),
        BusOptions.from_args(args),
        args.duration,
        args.clock,
        not args.no_realtime,
        args.controller_timeout,
    )


def _log_level_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--log-level",
        choices=("debug", "info", "warning", "error"),
        default="info",
        help="the event log on stderr: e-stops, resets, the lease, parameter changes, the rig (default %(default)s)",
    )


def _cmd_controller(args: argparse.Namespace) -> int:
    from controller.runtime.node import NodeOptions, main_controller
    from controller.wire.bus import BusOptions
    from rigsim.config import load_rig_config

    opts = NodeOptions(
        watchdog_s=args.watchdog,
        rig_timeout_s=args.rig_timeout,
        preset=args.preset,
        inversion=args.inversion,
        clock=args.clock,
        plant=args.plant,
        realtime=not args.no_realtime,
    )
    from controller.runtime.events import configure_logging

    configure_logging(args.log_level)
    return main_controller(load_rig_config(args.rig), BusOptions.from_args(args), opts, args.duration)


def _cmd_record(args: argparse.Namespace) -> int:
    import signal
    import threading

    from controller.runtime.recording import record
    from controller.wire.bus import BusOptions

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    # a file size limit (ulimit -f) fails the write (EFBIG), which the recorder reports, instead of
    # killing it silently; a file it cannot write is a RecordingError: one line, exit 2 (main)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    counts = record(args.file, BusOptions.from_args(args), args.duration, stop)
    print(json.dumps({"file": args.file, "messages": counts}))
    return 0


def _print_result(result: dict, as_json: bool) -> None:
    """A run's metrics: one JSON object, or one aligned line per key."""
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"  {key:<28} {value}")


def _cmd_replay(args: argparse.Namespace) -> int:
    from controller.offline.lockstep import progress_bar, run_scenario
    from controller.offline.recording_file import open_recording
    from controller.offline.replay import replay_input
    from rigsim.config import load_rig_config

    cfg = load_rig_config(args.rig)
    rec = open_recording(args.file)
    if rec.warning:  # a recorder killed before it finished the file: read what it wrote
        print(f"flexteleop {args.command}: warning: {rec.warning}", file=sys.stderr, flush=True)
    replay = replay_input(rec, preset=args.preset, rig=cfg)  # only what the controller accepted
    for line in replay.accepted.warnings():  # skipped messages, ignored stamps, disagreements
        print(f"flexteleop {args.command}: warning: {line}", file=sys.stderr, flush=True)
    sc = replay.scenario
    progress = progress_bar(sc.name) if args.progress or not args.json else None
    # the recorded parameters and inversion, unless --inversion asks for another one throughout
    params = replay.params
    recorded = str(params[0][1].get("inversion.mode", "flexible")) if params else "flexible"
    inversion = args.inversion or recorded
    if args.inversion is not None:
        params = tuple((t, {k: v for k, v in d.items() if k != "inversion.mode"}) for t, d in params)
    run, result = run_scenario(sc, cfg, inversion=inversion, progress=progress, params=params)
    if getattr(args, "plots", None):
        from controller.offline.plots import write_plots

        result["plots"] = [str(p) for p in write_plots(run, cfg, args.plots, f"{sc.name} ({inversion})")]
    result.update(replay.compare(run, cfg))  # live_vs_replay_rms_m, live_vs_replay_max_m
    result["start"] = {"from": replay.start_from, "actuators": [float(v) for v in sc.start], "preset": sc.preset,
                       "parameter_changes": max(0, len(params) - 1)}  # fmt: skip
    replay.annotate(result)  # what was accepted and refused; a recorded e-stop as the run's estop
    if rec.warning:
        result["warning"] = rec.warning
    _print_result(result, args.json)
    return 0


def _cmd_certs(args: argparse.Namespace) -> int:
    from controller.wire.certs import make_certs

    written = make_certs(args.dir, hosts=args.host, days=args.days, force=args.force)
    print(f"flexteleop certs: wrote {', '.join(p.name for p in written)} in {args.dir}")
    print(f"  run the secure bus with 'flexteleop up --secure {args.dir}'; keep ca.key off the robot's machines")
    return 0


def _cmd_bus_tool(args: argparse.Namespace) -> int:
    from controller.runtime.tools import run_tool
    from controller.wire.bus import BusOptions

    return run_tool(args.command, args, BusOptions.from_args(args))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexteleop",
        description="Teleoperation console, 1 kHz controller and simulated rig "
        "of a planar parallel robot with flexible links.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("modes", help="eigenfrequencies of links 2, 3 and of the locked robot")
    _rig_arg(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_cmd_modes)

    p = sub.add_parser("bench", help="run the benchmarks (figures quoted in the issues)")
    p.add_argument("--only", action="append", metavar="NAME",
                   help="run only this benchmark (repeatable); claims_exact (~35 min) only when named")  # fmt: skip
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    p.add_argument("--out", metavar="FILE", default=None, help="also write the JSON result to FILE")
    p.add_argument(
        "--runtime-seconds",
        type=float,
        default=None,
        metavar="S",
        help="length of the runtime benchmark's measured run, of each system benchmark phase, and of each "
        "kind of the secure-bus benchmark (default 60 s, 30 s, 120 s; 10 s, 6 s, 10 s with --quick)",
    )
    p.add_argument("--hog", action="store_true", help="the system benchmark drives with a CPU hog running")
    p.add_argument("--rig-process", action="store_true", help="the system benchmark with the rig as its own process")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("warmup", help="compile every 1 kHz kernel into numba's cache (a fresh clone's first run)")
    p.add_argument("--jobs", type=int, default=2, choices=(1, 2), help="processes compiling at once (default 2)")
    p.set_defaults(func=_cmd_warmup)

    p = sub.add_parser("zero-dynamics", help="zero dynamics of the flexible inversion: minimum phase or not")
    _rig_arg(p)
    p.add_argument(
        "--weights",
        type=float,
        nargs=4,
        metavar=("WP2", "WR2", "WP3", "WR3"),
        help="redefinition weights (default: assets/redefinition.toml)",
    )
    p.add_argument("--pose", type=float, nargs=3, metavar=("A", "B", "GAMMA"), help="working point [m m rad]")
    p.add_argument(
        "--method",
        choices=("fd", "exact"),
        default="fd",
        help="fd: finite-difference linearisation of (21) (the paper's); exact: reduced form",
    )
    p.add_argument("--search", action="store_true", help="brute-force search of minimum-phase weights")
    p.add_argument("--step", type=float, default=0.1, help="grid step of --search")
    p.add_argument("--top", type=int, default=15, help="how many ranked candidates --search prints")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_cmd_zero_dynamics)

    p = sub.add_parser("scenario", help="run a paper scenario in lockstep (controller + simulated rig)")
    _rig_arg(p)
    p.add_argument("name", help="scenario name in assets/scenarios (or a TOML path)")
    p.add_argument("--inversion", choices=("flexible", "rigid"), default="flexible")
    p.add_argument("--no-avoidance", action="store_true", help="obstacle avoidance off")
    p.add_argument("--no-braking", action="store_true", help="actuator-limit braking off")
    p.add_argument(
        "--no-feasibility", action="store_true", help="the feasibility stage off (the paper's pipeline as it is)"
    )
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: rig.toml's)")
    p.add_argument("--plant", choices=("default", "exact"), default="default",
                   help="default: RigSim (compiled); exact: geometrically exact beams (the 'exact' extra), "
                   "period by period, ~0.02 of real time")  # fmt: skip
    p.add_argument("--preset", default=None, help="avoidance preset instead of the scenario's (assets/presets)")
    p.add_argument("--plots", metavar="DIR", default=None, help="write figure-style PNGs into DIR")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--progress", action="store_true", help="the progress bar on stderr also with --json")
    p.set_defaults(func=_cmd_scenario)

    from controller.wire.bus import BusOptions

    p = sub.add_parser("simulate", help="drive a plant with prescribed actuator trajectories; write its true EE")
    _rig_arg(p)
    p.add_argument("--actuators", metavar="FILE", required=True,
                   help="CSV (t_s, a_m, b_m, gamma_rad [, a_dot_m_per_s, b_dot_m_per_s, gamma_dot_rad_per_s]) "
                   "or an MCAP recording (its encoders or setpoints; its camera frames are written alongside)")
    p.add_argument("--plant", default="default", choices=SIMULATE_PLANTS,
                   help="default: RigSim as configured; exact: geometrically exact beams (the 'exact' extra)")
    p.add_argument("--ideal-servos", action="store_true", help="the actuators follow the trajectory exactly")
    p.add_argument("--out", metavar="CSV", required=True, help="t_s, ee_x_m, ee_y_m, ee_theta_rad, the plant's q")
    p.add_argument("--progress", action="store_true", help="a progress bar on stderr")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("up", help="start simulated rig, controller and console; prints the console's URL")
    _rig_arg(p)
    BusOptions.add_arguments(p)
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument("--port", type=int, default=8080, help="the console's web port (default %(default)s)")
    p.add_argument("--no-console", action="store_true", help="rig and controller only (headless)")
    _log_level_arg(p)
    p.add_argument(
        "--trust-loopback",
        action="store_true",
        help="the console asks no operator token of its loopback page, even with --secure ('flexteleop console')",
    )
    p.add_argument("--record", metavar="FILE", default=None, help="also record every bus message to FILE (MCAP)")
    p.add_argument(
        "--clock",
        choices=("sleep", "busy"),
        default="sleep",
        help="the controller's period wait (default %(default)s; 'busy' spins a whole core for fewer late "
        "wake-ups: only where a core can be given to it)",
    )
    p.add_argument(
        "--rig-process",
        action="store_true",
        help="run the simulated rig as its own process on the bus, like a real rig (default: inside the "
        "controller's process, through the plant seam: half the CPU)",
    )
    _realtime_arg(p)
    p.add_argument(
        "--no-pin",
        action="store_true",
        help="do not give the controller a CPU of its own (controller.runtime.placement)",
    )
    p.set_defaults(func=_cmd_up)

    p = sub.add_parser(
        "certs", help="make the secure bus's certificates: a CA and one certificate per role (mTLS)"
    )
    p.add_argument("dir", help="the directory to write ca.pem, ca.key and <role>.pem/.key into")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name or address the certificates also name (the controller's, for a remote console); "
        "repeatable; localhost, 127.0.0.1 and ::1 always",
    )
    p.add_argument("--days", type=int, default=365, help="validity in days (default %(default)s)")
    p.add_argument("--force", action="store_true", help="replace certificates already in DIR")
    p.set_defaults(func=_cmd_certs)

    sub.add_parser(
        "console", help="the operator's browser console (viser); 'flexteleop console --help' for its options"
    )

    p = sub.add_parser("rigsim", help="the simulated rig as a bus process")
    _rig_arg(p)
    BusOptions.add_arguments(p)
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument(
        "--clock",
        choices=("busy", "sleep"),
        default="sleep",
        help="wait for each period by spinning or by sleeping (default %(default)s; see controller/runtime/clock.py)",
    )
    p.add_argument(
        "--controller-timeout",
        type=_positive_seconds,
        default=0.02,
        metavar="S",
        help="hold (reason controller_lost) after this long without a setpoint of its controller "
        "(default %(default)s s; controller/runtime/rig_claim.py)",
    )
    _realtime_arg(p)
    p.set_defaults(func=_cmd_rigsim)

    p = sub.add_parser("controller", help="the 1 kHz controller process")
    _rig_arg(p)
    BusOptions.add_arguments(p)
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--watchdog", type=float, default=0.2, help="stale-input time [s] (default %(default)s)")
    p.add_argument("--rig-timeout", type=float, default=0.1, help="rig-lost time [s] (default %(default)s)")
    p.add_argument("--preset", default="table3", help="avoidance preset (default %(default)s)")
    p.add_argument("--inversion", choices=("flexible", "rigid"), default="flexible")
    p.add_argument(
        "--clock",
        choices=("sleep", "busy"),
        default="sleep",
        help="wait for each period by sleeping or by spinning (one core at 100 %%, fewer late wake-ups) "
        "(default %(default)s; see controller/runtime/clock.py)",
    )
    _realtime_arg(p)
    p.add_argument(
        "--plant",
        choices=("bus", "inprocess"),
        default="bus",
        help="the rig it drives: a rig process or real rig on the bus, or the simulated rig in this "
        "process (default %(default)s; controller/runtime/node.py)",
    )
    _log_level_arg(p)
    p.set_defaults(func=_cmd_controller)

    p = sub.add_parser("record", help="record every bus message to an MCAP file (Foxglove-readable JSON)")
    BusOptions.add_arguments(p)
    p.add_argument("file", help="the MCAP file to write")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    p.set_defaults(func=_cmd_record)

    for name, text in (
        ("replay", "replay a recording's operator input and hands through the lockstep runner"),
        ("report", "figure-style plots of a recording (replayed in lockstep)"),
    ):
        p = sub.add_parser(name, help=text)
        _rig_arg(p)
        p.add_argument("file", help="an MCAP recording")
        p.add_argument(
            "--inversion", choices=("flexible", "rigid"), default=None,
            help="replay with this inversion throughout (default: the recorded one, flexible without)",
        )  # fmt: skip
        p.add_argument(
            "--preset", default=None,
            help="avoidance preset (default: the recording's and its parameters; table3 without)",
        )  # fmt: skip
        p.add_argument("--json", action="store_true", help="one JSON object on stdout")
        p.add_argument("--plots", metavar="DIR", default=None, required=name == "report", help="write PNGs into DIR")
        p.add_argument("--progress", action="store_true", help="the progress bar on stderr also with --json")
        p.set_defaults(func=_cmd_replay)

    p = sub.add_parser("status", help="print the controller's state summary and exit")
    BusOptions.add_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--timeout", type=float, default=3.0, help="give up after this many seconds")
    p.set_defaults(func=_cmd_bus_tool)

    p = sub.add_parser("drive", help="scripted command source: take authority, send a velocity, stop")
    BusOptions.add_arguments(p)
    p.add_argument("--vx", type=float, default=0.0, help="[m/s]")
    p.add_argument("--vy", type=float, default=0.0, help="[m/s]")
    p.add_argument("--omega", type=float, default=0.0, help="[rad/s]")
    p.add_argument("--duration", type=float, default=1.0, help="[s]")
    p.add_argument("--rate", type=float, default=100.0, help="command rate [Hz]")
    p.set_defaults(func=_cmd_bus_tool)

    for name, text in (("estop", "latch the emergency stop"), ("reset", "clear the e-stop (robot at rest)")):
        p = sub.add_parser(name, help=text)
        BusOptions.add_arguments(p)
        p.add_argument("--reason", default="operator command line", help="the e-stop reason")
        p.add_argument("--timeout", type=float, default=3.0, help="wait this long for the controller to act [s]")
        p.set_defaults(func=_cmd_bus_tool)

    p = sub.add_parser(
        "params",
        help="the controller's live parameters: 'get [NAME]' lists them, 'set NAME VALUE' changes one "
        "(takes the operator lease; refused while someone else operates)",
    )
    BusOptions.add_arguments(p)
    p.add_argument("action", choices=("get", "set"))
    p.add_argument("name", nargs="?", default=None, help="a parameter, e.g. filters.gamepad_cutoff_hz")
    p.add_argument("value", nargs="?", default=None, help="set: a number, numbers 'x,y,..', true/false, or a choice")
    p.add_argument("--force", action="store_true", help="set redefinition weights that are not minimum phase")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--timeout", type=float, default=3.0, help="wait this long for the controller [s]")
    p.set_defaults(func=_cmd_bus_tool)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["console"]:
        # the console is its own program (it imports no control code): hand over to it
        os.execv(sys.executable, [sys.executable, "-m", "console", *argv[1:]])
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except FlexTeleopError as exc:
        print(f"flexteleop {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
