"""Parses a Prometheus text exposition (stdin) with prometheus-client's own parser and prints
a JSON summary: metric families with their types, and the total count of each histogram."""

import json
import sys

from prometheus_client.parser import text_string_to_metric_families


def main() -> None:
    families = {}
    for family in text_string_to_metric_families(sys.stdin.read()):
        entry = families.setdefault(family.name, {"type": family.type, "count": 0.0, "samples": 0})
        for sample in family.samples:
            entry["samples"] += 1
            if sample.name.endswith("_count"):
                entry["count"] += sample.value
    json.dump(families, sys.stdout)


if __name__ == "__main__":
    main()
