"""The parameter panel against a real (browserless) viser server: controls come from the
controller's specs, a refusal shows its reason and snaps the control back."""

from __future__ import annotations

import socket
import types

import pytest
import viser

from console.panels import Panels, preset_values
from controller.wire import protocol as P


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def panels():
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    calls = []
    app = types.SimpleNamespace(
        scenario_names=["limit-braking"],
        set_params=lambda client, values, group, **kw: calls.append((client, values, group)),
        check_weights=lambda client, w: calls.append((client, {"check": w}, "redefinition")),
        **{
            name: (lambda *a, **k: None)
            for name in (
                "estop", "reset", "take", "release", "set_source", "set_camera", "add_hand", "remove_hand",
                "play_hand_script", "toggle_recording", "replay", "run_scenario", "apply_weights",
            )
        },  # fmt: skip
    )
    p = Panels(server, app)
    yield p, calls
    server.stop()


def _reply(ok=True, rho=0.35, errors=None) -> P.ParamsReply:
    return P.ParamsReply(
        sender="controller-1",
        seq=0,
        stamp_ns=0,
        ok=ok,
        values={"avoidance.rho_m": rho, "redefinition.weights": [0.9, 1.1, 0.8, 0.5], "braking.enabled": True},
        errors=errors or {},
        specs={
            "avoidance.rho_m": P.ParamSpec(
                group="avoidance", label="zone radius rho", unit="m", kind="float", minimum=0.05, maximum=1.0, step=0.01
            ),
            "redefinition.weights": P.ParamSpec(
                group="redefinition", label="w", kind="floats", minimum=0.0, maximum=2.0, step=0.05
            ),
            "braking.enabled": P.ParamSpec(group="braking", label="braking on", kind="bool"),
        },
    )


def test_controls_follow_the_specs(panels):
    p, _ = panels
    p.build_params(_reply())
    (rho,) = p.param_handles["avoidance.rho_m"]
    assert (rho.min, rho.max, rho.step, rho.value) == (0.05, 1.0, 0.01, 0.35)
    assert [h.value for h in p.param_handles["redefinition.weights"]] == [0.9, 1.1, 0.8, 0.5]
    assert p.param_handles["braking.enabled"][0].value is True


def test_a_refusal_shows_the_reason_and_snaps_the_slider_back(panels):
    p, _ = panels
    p.build_params(_reply())
    (rho,) = p.param_handles["avoidance.rho_m"]
    rho.value = 0.9  # what the operator dragged to
    p.show_reply(_reply(ok=False, rho=0.35, errors={"avoidance.rho_m": "the zone would hold a hand"}), "avoidance")
    assert rho.value == 0.35
    assert "the zone would hold a hand" in p.param_notes["avoidance"].content
    p.show_reply(_reply(ok=True, rho=0.4), "avoidance")  # accepted: the note clears
    assert rho.value == 0.4 and p.param_notes["avoidance"].content == ""


def test_no_answer_keeps_the_values_in_force(panels):
    p, _ = panels
    p.build_params(_reply())
    (rho,) = p.param_handles["avoidance.rho_m"]
    rho.value = 0.7
    p.show_reply(None, "avoidance")
    assert rho.value == 0.35 and "no answer" in p.param_notes["avoidance"].content


def test_presets_are_the_paper_tables():
    t2, t4 = preset_values("table2"), preset_values("table4")
    assert t2["avoidance.rho_m"] == 0.29 and t2["avoidance.v_max_m_per_s"] == 0.6
    assert t4["avoidance.pivot_factors"] == [1.0, 0.75, 0.5, 0.25, 0.0] and t4["avoidance.normal_rotation"] == -1


def test_switching_a_safety_function_off_asks_first(panels):
    """Issue 27: the safety switches sit in their own folder; unticking one sends nothing until
    the operator confirms, ticking it back on is sent at once."""
    p, calls = panels
    p.build_params(_reply())
    (box,) = p.param_handles["braking.enabled"]
    box.value = False  # the operator unticks it
    assert box.value is True and calls == [] and p._confirm["braking.enabled"].visible
    p._confirmed_off(types.SimpleNamespace(client_id=3), "braking.enabled")
    assert calls == [(3, {"braking.enabled": False}, "braking")] and not p._confirm["braking.enabled"].visible


def test_the_preset_in_force_is_named_or_said_modified(panels):
    p, _ = panels
    p.values = dict(preset_values("table3"))
    assert p.preset_in_force() == "Table 3"
    p.values["avoidance.sigma"] = 6.0  # one value off Table 3 (and two off Table 2: its rho too)
    assert p.preset_in_force() == "modified from Table 3"


def test_the_event_log_shows_newest_first_and_escapes_what_senders_wrote(panels):
    p, _ = panels
    ev = [
        P.ControllerEvent(sender="c", seq=k, stamp_ns=0, kind="estop", text=t, wall_time_s=1.8e9 + k)
        for k, t in enumerate(("first", "E-STOP latched by <script>alert(1)</script>"))
    ]
    p.show_events(ev, 2)
    text = p.event_log.content
    assert text.index("E-STOP latched") < text.index("first") and "<script>" not in text and "&lt;script&gt;" in text
