"""The front end's static check stays in force: every module of static/js opts in with
`// @ts-check`, the compiler is pinned exactly, and `make lint` runs it (`make jscheck`:
`tsc --project .ci/js/tsconfig.json`, which type-checks the JSDoc types and emits nothing)."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JS_DIR = ROOT / ".ci" / "js"


def test_every_front_end_module_is_type_checked() -> None:
    modules = sorted((ROOT / "static" / "js").glob("*.js"))
    assert modules
    unchecked = [m.name for m in modules if not m.read_text().startswith("// @ts-check\n")]
    assert unchecked == [], "start each with a `// @ts-check` line"
    config = json.loads((JS_DIR / "tsconfig.json").read_text())
    assert "../../static/js/*.js" in config["include"]
    options = config["compilerOptions"]
    assert options["checkJs"] is True and options["noEmit"] is True


def test_the_compiler_is_pinned_and_make_lint_runs_it() -> None:
    package = json.loads((JS_DIR / "package.json").read_text())
    version = package["devDependencies"]["typescript"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", version), "pin an exact version"
    lock = json.loads((JS_DIR / "package-lock.json").read_text())
    assert lock["packages"]["node_modules/typescript"]["version"] == version
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^lint: .*\bjscheck\b", makefile, re.M)
    assert "tsc --project $(JS_DIR)/tsconfig.json" in makefile
