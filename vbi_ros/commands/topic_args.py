"""``--topic NAME=TOPIC`` and ``--detector-config YAML`` (its ``topics:`` section): the one
topic map of the offline commands (detect, reference build, discover, fleet)."""
from __future__ import annotations

import argparse

from vbi_ros.contract import SPECS, TopicMap, topic_map_from_config
from vbi_ros.errors import UserError


def add_topic_arguments(p: argparse.ArgumentParser, config_option: bool = True) -> None:
    p.add_argument("--topic", action="append", default=[], metavar="NAME=TOPIC",
                   help=f"read contract stream NAME ({', '.join(SPECS)}) from TOPIC, e.g. "
                        "front_imu=/imu_front/data (repeatable; overrides the config's topics:)")
    if config_option:
        p.add_argument("--detector-config", default=None, metavar="YAML",
                       help="detector.yaml (or a flat mapping); its topics: section maps the topics")


def load_yaml_mapping(path: str | None, what: str = "--detector-config") -> dict:
    if not path:
        return {}
    import yaml
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f"{what} {path}: {exc}") from None
    if not isinstance(doc, dict):
        raise UserError(f"{what} {path}: must be a mapping of parameters")
    return doc


def topic_map_from_args(args: argparse.Namespace) -> TopicMap:
    base = topic_map_from_config(load_yaml_mapping(getattr(args, "detector_config", None)
                                                    or getattr(args, "config", None)))
    return TopicMap.parse(getattr(args, "topic", None) or [], base)
