"""The loop's ROS environment (`blade_ros.session.loop_environment`): isolated by default,
what the user exported or asked for honoured."""

from __future__ import annotations

import os

import pytest

from blade_ros.session import PRIVATE_DOMAINS, loop_environment


def test_defaults_are_a_private_domain_on_this_host() -> None:
    env = loop_environment({"PATH": "/bin"})
    assert int(env["ROS_DOMAIN_ID"]) in PRIVATE_DOMAINS
    assert env["ROS_DOMAIN_ID"] != "0"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_STATIC_PEERS" not in env
    assert env["PATH"] == "/bin"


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
