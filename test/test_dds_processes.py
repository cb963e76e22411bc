"""System test: separate node processes talk over Fast DDS with the shipped environment."""

import json
import subprocess
import sys

from scanbot_common import dds


def _probe(role, env, *args):
    cmd = [sys.executable, "-m", "scanbot_common.dds_probe", role, *args]
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_large_images_cross_process_intact_on_private_domain(ros_domain):
    env = dds.node_environment(domain_id=ros_domain)
    common = ["--kind", "image640", "--qos", "command", "--count", "20", "--rate-hz", "10"]
    sub = _probe("sub", env, *common, "--timeout-s", "60")
    pub = _probe("pub", env, *common, "--timeout-s", "60")
    out, err = sub.communicate(timeout=120)
    pub.communicate(timeout=60)
    assert sub.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert result["received"] == 20 and result["corrupt"] == 0, result
    assert pub.returncode == 0


def test_other_domain_hears_nothing(ros_domain):
    other = ros_domain + 1 if ros_domain < dds.MAX_DOMAIN_ID else ros_domain - 1
    common = ["--kind", "image320", "--qos", "command", "--count", "5"]
    sub = _probe("sub", dds.node_environment(domain_id=other), *common, "--timeout-s", "6")
    pub = _probe("pub", dds.node_environment(domain_id=ros_domain), *common, "--timeout-s", "5")
    out, _ = sub.communicate(timeout=60)
    pub.communicate(timeout=60)
    assert json.loads(out.strip().splitlines()[-1])["received"] == 0
    assert pub.returncode == 2, "the publisher must not find a subscriber on another domain"
