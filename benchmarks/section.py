"""One benchmark section in a process of its own: `python -m benchmarks.section NAME OUT.json`.

Writes the section's figures plus `_max_rss_mib`, this process's peak resident memory (MiB).
"""

from __future__ import annotations

import importlib
import json
import resource
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    name, out = argv
    res: dict[str, object] = importlib.import_module(f"benchmarks.{name}").run()
    res["_max_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    Path(out).write_text(json.dumps(res, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
