"""The loop's ROS environment (`blade_ros.session.loop_environment`): isolated by default,
what the user exported or asked for honoured."""

from __future__ import annotations

import os

import pytest

from blade_ros.session import PRIVATE_DOMAINS, domains_in_use, loop_environment, private_domain


def test_defaults_are_a_private_domain_on_this_host() -> None:
    env = loop_environment({"PATH": "/bin"})
    assert int(env["ROS_DOMAIN_ID"]) in PRIVATE_DOMAINS
    assert env["ROS_DOMAIN_ID"] != "0"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_STATIC_PEERS" not in env
    assert env["PATH"] == "/bin"


def test_the_private_domain_is_a_free_one_at_random() -> None:
    """A domain whose discovery port a process has bound is in use; the private domain is
    drawn among the others (here: every domain taken but one)."""
    import socket

    keep = 77
    socks = []
    try:
        for d in PRIVATE_DOMAINS:
            if d == keep or d in domains_in_use():
                continue
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", 7400 + 250 * d + 11))  # a unicast port of domain d
            socks.append(s)
        used = domains_in_use()
        assert used >= set(PRIVATE_DOMAINS) - {keep}
        if keep not in used:  # (another process may have it)
            assert {private_domain() for _ in range(20)} == {keep}
    finally:
        for s in socks:
            s.close()
    draws = {private_domain() for _ in range(200)}
    assert len(draws) > 20  # not a function of the process id


def test_exported_settings_are_honoured() -> None:
    base = {"ROS_DOMAIN_ID": "0", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert loop_environment(base) == base


def test_explicit_choices_win() -> None:
    base = {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env = loop_environment(base, domain=42, discovery="subnet")
    assert (env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"]) == ("42", "SUBNET")
    env = loop_environment(base, peers=["10.0.0.2", "hostb"])
    assert env["ROS_STATIC_PEERS"] == "10.0.0.2;hostb"
    # --peers implies --discovery peers: LOCALHOST (no multicast) + the static peers; OFF
    # would make rmw_fastrtps ignore the peers
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert base == {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


@pytest.mark.parametrize(("kwargs", "text"), [({"domain": 233}, "0..232"),
                                               ({"discovery": "lan"}, "expected one of")])
def test_bad_choices_are_named(kwargs: dict[str, object], text: str) -> None:
    with pytest.raises(ValueError, match=text):
        loop_environment(dict(os.environ), **kwargs)  # type: ignore[arg-type]
