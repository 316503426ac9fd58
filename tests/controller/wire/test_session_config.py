"""Zenoh configurations of the processes (controller/wire/bus.py, controller/wire/secure.py),
checked without a bus: what each role listens on and dials, the hub's access control, and the
combinations that are refused."""

from __future__ import annotations

import argparse
import json

import pytest
import zenoh

from controller.runtime.up import _bus_args, _dial, check_bus_args
from controller.wire import protocol as P
from controller.wire.bus import DEFAULT_ENDPOINT, LOOPBACK_ANY_PORT, BusOptions, session_config
from controller.wire.certs import ROLES, make_certs
from controller.wire.secure import POLICY, SECURE_ENDPOINT, access_control
from controller.wire.secure import session_config as secure_config
from rigsim.errors import ConfigError


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certs(d)
    return str(d)


def _endpoints(conf: zenoh.Config, what: str):
    return json.loads(conf.get_json(f"{what}/endpoints"))


# --- the plain bus -------------------------------------------------------------------------------
def test_plain_default_controller_listens_on_loopback_and_the_others_dial_it():
    ctl = session_config(BusOptions(), "controller")
    assert _endpoints(ctl, "listen") == [DEFAULT_ENDPOINT]
    for role in ("rig", "console", "tool"):
        c = session_config(BusOptions(), role)
        assert _endpoints(c, "listen") == [LOOPBACK_ANY_PORT]
        assert _endpoints(c, "connect") == [DEFAULT_ENDPOINT]


def test_a_config_file_is_the_base_and_listen_connect_replace_its_endpoints(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:9001"] }, connect: { endpoints: ["tcp/127.0.0.1:9002"] },'
                 ' transport: { link: { tx: { lease: 2000 } } } }')  # fmt: skip
    as_is = session_config(BusOptions(config_file=str(f)), "controller")
    assert _endpoints(as_is, "listen") == ["tcp/127.0.0.1:9001"]
    assert _endpoints(as_is, "connect") == ["tcp/127.0.0.1:9002"]
    combined = session_config(
        BusOptions(config_file=str(f), listen=("tcp/127.0.0.1:9003",), connect=("tcp/127.0.0.1:9004",)), "controller"
    )
    assert _endpoints(combined, "listen") == ["tcp/127.0.0.1:9003"]
    assert _endpoints(combined, "connect") == ["tcp/127.0.0.1:9004"]
    assert json.loads(combined.get_json("transport/link/tx/lease")) == 2000  # the rest of the file kept


def test_a_config_file_without_a_listener_listens_on_loopback_not_on_every_interface(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text("{ transport: { link: { tx: { lease: 2000 } } } }")
    assert _endpoints(session_config(BusOptions(config_file=str(f)), "rig"), "listen") == [LOOPBACK_ANY_PORT]


def test_a_bad_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="--zenoh-config.*nope"):
        session_config(BusOptions(config_file=str(tmp_path / "nope.json5")), "rig")


# --- the secure bus ------------------------------------------------------------------------------
@pytest.mark.parametrize("role", ROLES)
def test_every_role_has_a_config_zenoh_accepts(certs, role):
    conf = session_config(BusOptions(secure=certs), role)
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"].endswith("ca.pem")
    assert tls["connect_certificate"].endswith(f"{role}.pem")
    assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]  # no plain TCP listener
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_the_controller_is_the_hub_and_the_others_dial_it_and_listen_on_nothing(certs):
    hub = secure_config(certs, "controller", "p")
    assert hub["mode"] == "router" and hub["listen"]["endpoints"] == [SECURE_ENDPOINT]
    assert hub["access_control"]["enabled"] and hub["access_control"]["default_permission"] == "deny"
    for role in ("rig", "console", "tool"):
        c = secure_config(certs, role, "p", connect=("tls/10.0.0.7:7447",))
        assert c["mode"] == "client" and c["listen"]["endpoints"] == []
        assert c["connect"]["endpoints"] == ["tls/10.0.0.7:7447"]
        assert "access_control" not in c


def test_the_hub_allows_each_role_only_its_traffic():
    acl = access_control("flexteleop")
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {role: [role] for role in POLICY}  # a second "controller" certificate: nothing
    allowed: dict[str, set[tuple[str, str, str]]] = {}
    for pol in acl["policies"]:
        (role,) = pol["subjects"]
        for rid in pol["rules"]:
            r = rules[rid]
            assert r["permission"] == "allow"
            allowed.setdefault(role, set()).update((f, m, k) for f in r["flows"] for m in r["messages"]
                                                   for k in r["key_exprs"])  # fmt: skip

    def puts(role: str, flow: str) -> set[str]:
        return {k for f, m, k in allowed[role] if f == flow and m == "put"}

    key = lambda n: P.key("flexteleop", n)  # noqa: E731
    assert key("controller/setpoint") not in puts("console", "ingress")  # a console cannot move the rig
    assert puts("rig", "ingress") == {key("rig/measurement")}
    assert puts("tool", "ingress") == {key("controller/estop"), key("recorder/status")}  # a tool cannot command
    assert {key("console/cmd"), key("console/lease"), key("controller/reset")} <= puts("console", "ingress")
    assert key("console/cmd") not in puts("console", "egress")  # one console never sees another's token
    assert key("controller/setpoint") not in puts("console", "egress")  # nor the controller's claim token
    assert key("controller/setpoint") in puts("rig", "egress")
    assert ("ingress", "query", key("controller/params")) in allowed["console"]
    assert not any(m == "query" for _, m, _ in allowed["tool"] | allowed["rig"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"role": "console", "listen": ("tls/127.0.0.1:7000",)}, "only the controller listens"),
        ({"role": "controller", "listen": ("tcp/127.0.0.1:7000",)}, "only tls/"),
        ({"role": "rig", "connect": ("tcp/127.0.0.1:7000",)}, "only tls/"),
        ({"role": "admin"}, "role"),
    ],
)
def test_secure_endpoints_that_cannot_work_are_refused(certs, kwargs, match):
    role = kwargs.pop("role")
    with pytest.raises(ConfigError, match=match):
        secure_config(certs, role, "p", **kwargs)


def test_secure_refuses_a_config_file_and_a_mode(certs, tmp_path):
    with pytest.raises(ConfigError, match="--zenoh-config"):
        BusOptions(secure=certs, config_file=str(tmp_path / "z.json5")).check()
    with pytest.raises(ConfigError, match="--mode"):
        BusOptions(secure=certs, mode="client").check()


def test_secure_without_certificates_says_how_to_make_them(tmp_path):
    with pytest.raises(ConfigError, match="flexteleop certs"):
        session_config(BusOptions(secure=str(tmp_path)), "console")


# --- flexteleop up hands each child its own endpoints ---------------------------------------------
def _up_args(**kw) -> argparse.Namespace:
    base = {"prefix": "p", "mode": "peer", "listen": [], "connect": [], "zenoh_config": None, "secure": None}
    return argparse.Namespace(**{**base, **kw})


def test_up_gives_the_controller_the_listener_and_the_others_its_address():
    args = _up_args(listen=["tls/0.0.0.0:7447"], secure="/c")
    assert _bus_args(args, listener=True)[-4:] == ["--listen", "tls/0.0.0.0:7447", "--secure", "/c"]
    assert _bus_args(args, listener=False)[-4:] == ["--connect", "tls/127.0.0.1:7447", "--secure", "/c"]
    assert _dial("tcp/[::]:9") == "tcp/[::1]:9" and _dial("tls/robot.lab:7447") == "tls/robot.lab:7447"


def test_up_with_a_config_file_needs_the_controllers_endpoint(tmp_path):
    with pytest.raises(ConfigError, match="--listen"):
        check_bus_args(_up_args(zenoh_config=str(tmp_path / "z.json5")))
    args = _up_args(zenoh_config="z.json5", listen=["tcp/127.0.0.1:9001"])
    check_bus_args(args)
    other = _bus_args(args, listener=False)
    assert other[other.index("--connect") + 1] == "tcp/127.0.0.1:9001"
    assert other[other.index("--listen") + 1] == "tcp/127.0.0.1:0"  # not the file's (the controller's)
