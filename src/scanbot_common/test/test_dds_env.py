"""The node environment helper and the shipped Fast DDS profile."""

import xml.etree.ElementTree as ET

import pytest

from scanbot_common import dds


def test_profile_has_large_shm_segment_and_no_builtin_transports():
    root = ET.parse(dds.profile_path()).getroot()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    sizes = [int(e.text) for e in root.iterfind(".//f:segment_size", ns)]
    assert sizes and min(sizes) >= 16 * 1024 * 1024
    assert root.find(".//f:useBuiltinTransports", ns).text == "false"
    users = [e.text for e in root.iterfind(".//f:userTransports/f:transport_id", ns)]
    assert set(users) == {"scanbot_shm", "scanbot_udp"}


def test_node_environment_fields():
    env = dds.node_environment(domain_id=17, base={"PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "17"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert env[dds.PROFILE_VAR] == str(dds.profile_path())
    assert env["PATH"] == "/bin"
    plain = dds.node_environment(use_profile=False, base={dds.PROFILE_VAR: "x"})
    assert dds.PROFILE_VAR not in plain


@pytest.mark.parametrize(
    "kwargs", [{"domain_id": 102}, {"domain_id": -1}, {"discovery_range": "OFF"}]
)
def test_node_environment_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        dds.node_environment(base={}, **kwargs)


def test_a_respawned_node_gets_the_udp_only_profile():
    root = ET.parse(dds.udp_profile_path()).getroot()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    assert [e.text for e in root.iterfind(".//f:transport_descriptor/f:type", ns)] == ["UDPv4"]
    assert root.find(".//f:useBuiltinTransports", ns).text == "false"
    env = dds.node_environment(domain_id=5, base={"PATH": "/bin"})
    again = dds.respawn_environment(env)
    assert again[dds.PROFILE_VAR] == str(dds.udp_profile_path())
    assert {k: v for k, v in again.items() if k != dds.PROFILE_VAR} == {
        k: v for k, v in env.items() if k != dds.PROFILE_VAR
    }
    assert env[dds.PROFILE_VAR] == str(dds.profile_path()), "the original is not changed"
    mine = {**env, dds.PROFILE_VAR: "/etc/my_profile.xml"}
    assert dds.respawn_environment(mine)[dds.PROFILE_VAR] == "/etc/my_profile.xml"
