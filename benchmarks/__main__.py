"""Run every benchmark module (or those named on the command line) and write the figures."""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def _modules(selected: list[str]) -> list[str]:
    names = sorted(p.stem for p in Path(__file__).parent.glob("bench_*.py"))
    if selected:
        names = [n for n in names if any(s in n for s in selected)]
    return names


def main(argv: list[str]) -> int:
    RESULTS.mkdir(exist_ok=True)
    out_json = RESULTS / "latest.json"
    figures: dict[str, object] = {}
    if argv and out_json.exists():  # partial run: keep the other sections
        figures = json.loads(out_json.read_text()).get("sections", {})
    for name in _modules(argv):
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        mod = importlib.import_module(f"benchmarks.{name}")
        res = mod.run()
        res["_wall_s"] = round(time.perf_counter() - t0, 2)
        figures[name] = res
        for k, v in res.items():
            print(f"   {k}: {v}", flush=True)
    doc = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sections": figures,
    }
    out_json.write_text(json.dumps(doc, indent=2, default=str))
    lines = [f"# Benchmark figures ({doc['written']})", ""]
    for sec, res in figures.items():
        lines.append(f"## {sec}")
        lines += [f"- {k}: {v}" for k, v in dict(res).items()]  # type: ignore[call-overload]
        lines.append("")
    (RESULTS / "latest.md").write_text("\n".join(lines))
    print(f"wrote {out_json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
