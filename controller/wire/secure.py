"""The secure bus: mutual TLS and Zenoh access control, one configuration per role.

``--secure DIR`` (the certificates of :mod:`controller.wire.certs`) makes a process's Zenoh
session this one:

- **a hub and its clients.** The controller runs a Zenoh *router* that listens on
  ``tls/127.0.0.1:7447`` (or ``--listen``); every other process (rig, console, tools) is a
  *client* that connects to it (``--connect``) and listens on nothing. Every message between two
  processes goes through the controller's router, so its access control sees all of them.
- **mutual TLS.** Every link is TLS 1.3 with a certificate of the bus's authority on both sides;
  a session without one is refused at the handshake and reads or writes nothing. A client checks
  that the hub's certificate names the host it dialled (``flexteleop certs --host``).
- **access control by role.** The router denies by default and allows each certificate's common
  name (its role) exactly the traffic of :data:`POLICY`: an operator (``console``) puts commands,
  hands, the lease, resets and e-stops and asks for parameters; the ``rig`` puts measurements
  and receives setpoints; a ``tool`` watches every key and may only put e-stops and a
  recorder's status (``recorder/status``), which the consoles receive. Any other
  certificate of the authority (a second ``controller``) gets nothing. The lease token keeps
  working on top: of two operators, only the lease holder commands.

The operator's messages carry its lease token, the setpoints the controller's claim token; on
the secure bus only the controller and the tools receive the operator's (a second console does
not), and only the rig and the tools the setpoints: no token travels to every subscriber.
:func:`session_config` returns the whole configuration as a plain dict (tested without a bus);
:func:`controller.wire.bus.open_session` opens it.
"""

from __future__ import annotations

from collections.abc import Sequence

from controller.wire import protocol as P
from controller.wire.certs import ROLES, cert_paths
from rigsim.errors import ConfigError

SECURE_ENDPOINT = "tls/127.0.0.1:7447"

# role -> what its certificate may do at the hub, as (flow, message, protocol keys); "**" is
# every key under the prefix. Declarations are allowed to everyone with a certificate: what
# reaches a subscriber is decided by the puts it may receive (egress).
POLICY: dict[str, tuple[tuple[str, str, tuple[str, ...]], ...]] = {
    "console": (
        ("ingress", "put", ("console/cmd", "console/hands", "console/lease", "controller/estop", "controller/reset")),
        ("ingress", "query", ("controller/params",)),
        ("egress", "reply", ("controller/params",)),
        ("egress", "put", ("controller/state", "controller/events", "rig/measurement", "controller/estop",
                           "recorder/status", "controller/params_values")),  # fmt: skip
    ),
    "rig": (
        ("ingress", "put", ("rig/measurement",)),
        ("egress", "put", ("controller/setpoint", "controller/hands")),
    ),
    "tool": (
        ("ingress", "put", ("controller/estop", "recorder/status")),  # a recorder says how it is
        ("egress", "put", ("**",)),
    ),
}
DECLARATIONS = (
    ("ingress", "declare_subscriber"),
    ("egress", "declare_subscriber"),
    ("egress", "declare_queryable"),
)


def _keys(prefix: str, names: Sequence[str]) -> list[str]:
    return [f"{prefix}/**" if n == "**" else P.key(prefix, n) for n in names]


def access_control(prefix: str) -> dict:
    """The hub's access control (module doc): deny by default, :data:`POLICY` per role."""
    rules: list[dict] = []
    policies: list[dict] = []
    subjects = [{"id": role, "cert_common_names": [role]} for role in POLICY]
    for flow, message in DECLARATIONS:
        rules.append(
            {"id": f"declare-{flow}-{message}", "permission": "allow", "flows": [flow], "messages": [message],
             "key_exprs": [f"{prefix}/**"]}
        )  # fmt: skip
    declare_ids = [r["id"] for r in rules]
    for role, grants in POLICY.items():
        ids = []
        for i, (flow, message, names) in enumerate(grants):
            rule_id = f"{role}-{i}-{flow}-{message}"
            rules.append(
                {"id": rule_id, "permission": "allow", "flows": [flow], "messages": [message],
                 "key_exprs": _keys(prefix, names)}
            )  # fmt: skip
            ids.append(rule_id)
        policies.append({"id": f"{role}-policy", "rules": [*declare_ids, *ids], "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def session_config(
    directory: str,
    role: str,
    prefix: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    wait_s: float | None = None,
) -> dict:
    """The Zenoh configuration of ``role`` on the secure bus (module doc) with the certificates
    in ``directory``. ``listen`` (controller only) and ``connect`` replace the default
    endpoints; they must be ``tls/`` endpoints. A client's session opens once it reaches the
    hub: it waits up to ``wait_s`` [s] for it (None: as long as it takes)."""
    if role not in ROLES:
        raise ConfigError("role", f"must be one of {ROLES}, got {role!r}")
    for e in (*listen, *connect):
        if not e.startswith("tls/"):
            raise ConfigError("endpoint", f"the secure bus speaks only tls/ endpoints, got {e!r}")
    hub = role == "controller"
    if listen and not hub:
        raise ConfigError(
            "--listen", f"on the secure bus only the controller listens; the {role} connects to it (--connect)"
        )
    ca, cert, key = cert_paths(directory, role)
    tls = {
        "root_ca_certificate": str(ca),
        "enable_mtls": True,
        "connect_certificate": str(cert),
        "connect_private_key": str(key),
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }
    conf: dict = {
        "mode": "router" if hub else "client",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tls": tls}},
    }
    if hub:
        tls["listen_certificate"] = str(cert)
        tls["listen_private_key"] = str(key)
        conf["listen"] = {"endpoints": list(listen) or [SECURE_ENDPOINT]}
        conf["connect"] = {"endpoints": list(connect)}
        conf["access_control"] = access_control(prefix)
    else:
        # a client waits for its hub (started at the same time by 'flexteleop up') and, when the
        # link drops, dials it again: retried every 0.25-1 s, never given up
        conf["listen"] = {"endpoints": []}
        conf["connect"] = {
            "endpoints": list(connect) or [SECURE_ENDPOINT],
            "timeout_ms": -1 if wait_s is None else max(1, int(wait_s * 1000)),
            "exit_on_failure": True,
            "retry": {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2},
        }
    return conf
