"""Run every benchmark section (or those named on the command line) and write the figures.

`python -m benchmarks` (`make bench`) runs each `bench_*.py` module in a subprocess of its
own, so that each section's peak memory (`_max_rss_mib`, the section process's ru_maxrss) and
wall time (`_wall_s`) are its own and not those of a shared process. `python -m benchmarks
tuner sim` runs only the sections whose names contain one of the words and keeps the other
sections' figures from the previous run. Paths in the figures are relative to the repository.
`--labels FILE` hands a reachability labels file (`python -m benchmarks.reach_labels`) to
the sections, in the environment variable LABELS_ENV: the cohort sections then report
reachable and unreachable patients apart. `make bench` hands the 48 patients' labels
(benchmarks/results/reach_labels_seed0.jsonl); `make bench LABELS=FILE` another file,
`make bench LABELS=` none. `--help` prints this text.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
LABELS_ENV = "KNEETUNE_BENCH_LABELS"
ROOT = Path(__file__).resolve().parents[1]


def _modules(selected: list[str]) -> list[str]:
    names = sorted(p.stem for p in Path(__file__).parent.glob("bench_*.py"))
    if selected:
        names = [n for n in names if any(s in n for s in selected)]
    return names


def _relative(value: object) -> object:
    """Figures name files relative to the repository root, never by absolute path."""
    if isinstance(value, str) and value.startswith(str(ROOT) + os.sep):
        return os.path.relpath(value, ROOT)
    if isinstance(value, dict):
        return {k: _relative(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_relative(v) for v in value]
    return value


def run_section(name: str) -> dict[str, object]:
    """Run one section in a fresh interpreter; its figures plus _wall_s and _max_rss_mib."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "benchmarks.section", name, str(out)], cwd=ROOT, check=False
        )
        wall = round(time.perf_counter() - t0, 2)
        if proc.returncode != 0 or not out.exists():
            return {"_error": f"section exited with code {proc.returncode}", "_wall_s": wall}
        res: dict[str, object] = json.loads(out.read_text())
    res["_wall_s"] = wall
    return res


def write_markdown(doc: dict[str, object]) -> None:
    """benchmarks/results/latest.md from the figures document (latest.json)."""
    lines = [f"# Benchmark figures ({doc['written']})", ""]
    lines.append("Written by `make bench` (`python -m benchmarks`); each section ran in its own")
    lines.append("process: `_max_rss_mib` is that process's peak memory, `_wall_s` its wall time.")
    lines.append("")
    sections = doc["sections"]
    assert isinstance(sections, dict)
    for sec, res in sections.items():
        lines.append(f"## {sec}")
        lines += [f"- {k}: {v}" for k, v in dict(res).items()]
        lines.append("")
    (RESULTS / "latest.md").write_text("\n".join(lines))


def main(argv: list[str]) -> int:
    if {"-h", "--help"} & set(argv):
        print(__doc__)
        return 0
    if "--labels" in argv:
        i = argv.index("--labels")
        if i + 1 >= len(argv) or not Path(argv[i + 1]).is_file():
            print("benchmarks: --labels needs an existing labels file (python -m "
                  "benchmarks.reach_labels writes one)")  # fmt: skip
            return 2
        # repository-relative when inside it (sections run in ROOT), so that reports name no
        # absolute path
        os.environ[LABELS_ENV] = str(_relative(str(Path(argv[i + 1]).resolve())))
        argv = argv[:i] + argv[i + 2 :]
    RESULTS.mkdir(exist_ok=True)
    out_json = RESULTS / "latest.json"
    figures: dict[str, object] = {}
    if argv and out_json.exists():  # partial run: keep the other sections
        figures = json.loads(out_json.read_text()).get("sections", {})
    failed = []
    for name in _modules(argv):
        print(f"== {name}", flush=True)
        res = _relative(run_section(name))
        assert isinstance(res, dict)
        figures[name] = res
        if "_error" in res:
            failed.append(name)
        for k, v in res.items():
            print(f"   {k}: {v}", flush=True)
    doc = {
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sections": figures,
    }
    out_json.write_text(json.dumps(doc, indent=2, default=str))
    write_markdown(doc)
    print(f"wrote {out_json.relative_to(ROOT)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
