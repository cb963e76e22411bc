"""The shipped Foxglove layout and RViz config name only topics the graph publishes and the bag
holds (a renamed topic would leave a panel silently empty), with the QoS those topics offer."""

import json
import re
from pathlib import Path

import yaml

from scanbot_bringup.recorder_node import DEFAULT_TOPICS, LATCHED_TOPICS, parse_topic

CONFIG = Path(__file__).resolve().parents[1] / "config"
RECORDED = {parse_topic(s)[0]: parse_topic(s)[1] for s in DEFAULT_TOPICS}


def _foxglove_topics(layout: dict) -> set[str]:
    topics = set()
    for cfg in layout["configById"].values():
        topics |= set(cfg.get("topics", {}))
        if cfg.get("imageMode", {}).get("imageTopic"):
            topics.add(cfg["imageMode"]["imageTopic"])
        for path in cfg.get("paths", []):
            topics.add(re.match(r"(/[^.\[]+)", path["value"]).group(1))
        if "topicPath" in cfg:
            topics.add(re.match(r"(/[^.\[]+)", cfg["topicPath"]).group(1))
    return topics


def _panel_ids(node) -> set[str]:
    if isinstance(node, str):
        return {node}
    return _panel_ids(node["first"]) | _panel_ids(node["second"])


def test_foxglove_layout_shows_recorded_topics():
    layout = json.loads((CONFIG / "foxglove_layout.json").read_text())
    assert _panel_ids(layout["layout"]) == set(layout["configById"]), "every panel placed"
    topics = _foxglove_topics(layout)
    assert topics, "the layout shows something"
    assert topics <= set(RECORDED), sorted(topics - set(RECORDED))
    assert {"/scanbot/map_cloud", "/scanbot/occupancy", "/scanbot/path", "/scanbot/roi_goal",
            "/scanbot/nbv_goal", "/scanbot/markers", "/camera/depth/image_raw",
            "/scanbot/progress"} <= topics  # fmt: skip
    assert layout["configById"]["3D!scanbot"]["followTf"] == "base_link"


def test_rviz_config_shows_recorded_topics_with_their_durability():
    cfg = yaml.safe_load((CONFIG / "scanbot.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "map"
    shown = {}
    for d in vm["Displays"]:
        topic = d.get("Topic", {}).get("Value")
        if topic:
            shown[topic] = d["Topic"]
    assert set(shown) <= set(RECORDED), sorted(set(shown) - set(RECORDED))
    assert {"/scanbot/map_cloud", "/scanbot/occupancy", "/scanbot/markers"} <= set(shown)
    for topic, qos in shown.items():  # a volatile subscriber never gets a latched map
        want = "Transient Local" if topic in LATCHED_TOPICS else None
        assert qos.get("Durability Policy") == want or want is None, (topic, qos)
    assert any(d["Class"] == "rviz_default_plugins/TF" for d in vm["Displays"])
