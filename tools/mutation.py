"""Mutation testing of the safety-critical modules, module by module (issue 16).

    nice -n 19 .venv/bin/python tools/mutation.py               # every module, then the table
    nice -n 19 .venv/bin/python tools/mutation.py hilbridge.core.safety   # one module
    nice -n 19 .venv/bin/python tools/mutation.py --unresolved hilbridge.codec  # after new tests
    .venv/bin/python tools/mutation.py --report                 # the table of the last runs

Runs ``mutmut run "<module>.*"`` (configured in pyproject.toml: ``[tool.mutmut]`` and, per
module, the tests that may kill its mutants in ``[tool.hilbridge.mutation.tests]``) for each
module of that table, records how long each took, and prints per module: mutants killed
(a test failed, or the mutant hung: timeout), survived, not covered by any selected test,
the score ``killed / (total - skipped)`` and the survivors' names (``mutmut show NAME`` shows
one, ``mutmut apply NAME`` writes it to the tree to debug).

Equivalent mutants (no test can kill them: the program behaves the same) are listed in
``[tool.hilbridge.mutation.equivalent]``, one entry per mutant: its name, the mutated line and
why it is equivalent. An entry counts only while mutmut's mutant of that name still contains
that line (mutant numbers shift when a function changes: a stale entry is reported and the
mutant counts as a survivor again). They are excluded from the score and listed apart.
(mutmut itself only skips whole lines, ``# pragma: no mutate``, which would also drop the
killable mutants of the same line.)

``--unresolved`` runs only the module's mutants that no earlier run killed (survivors, not
covered, not run yet): after adding tests, the kills of the last run stand (more tests cannot
un-kill a mutant; mutmut itself resets the verdicts of a function whose code or whose tests
changed). If the module's source changed since its last run, mutant numbers may have shifted:
then the whole module runs.

"Before" scores (issue 16's closing note: the tests of an older commit against the current
code): a copy of the current tree with ``tests/`` from that commit (mechanical renames only,
say which), the current ``tests/conftest.py``, ``pyproject.toml`` and ``tools/``, and the same
command run in that copy (``.venv`` of the worktree; it runs mutmut in its own ``mutants/``).

Exit status 1 if a module scores below ``--min-score`` (default 90 %). Not in CI: a full
run takes tens of minutes on two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
TIMES = MUTANTS / "hilbridge-mutation-times.json"

#: mutmut's exit codes of a mutant run (mutmut.stats.status_by_exit_code), by our category
KILLED = {1, 3, 36, 37, -24, 24, 152, 255, -11, -9}  # failed, hung (timeout), crashed
SURVIVED = {0}
NO_TESTS = {5, 33}
SKIPPED = {34}


def _config() -> dict[str, Any]:
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())
    config: dict[str, Any] = table["tool"]["hilbridge"]["mutation"]
    return config


def modules() -> list[str]:
    return list(_config()["tests"])


def equivalents() -> dict[str, dict[str, str]]:
    """The equivalent-mutant table: name -> {"line": mutated line, "why": reason}."""
    table: dict[str, dict[str, str]] = _config().get("equivalent", {})
    return table


def mutant_source(name: str) -> str | None:
    """The source of mutmut's mutated function ``name`` (in mutants/src), None if absent."""
    for sep in (".x\u01c1", ".x_"):
        if sep in name:
            module, func = name.split(sep, 1)
            func = sep[1:] + func
            break
    else:
        return None
    base = MUTANTS / "src" / Path(*module.split("."))
    path = base.with_suffix(".py") if base.with_suffix(".py").exists() else base / "__init__.py"
    if not path.exists():
        return None
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.lstrip().startswith(f"def {func}("):
            indent = len(line) - len(line.lstrip())
            # the signature may span lines (its closing ") -> T:" is at the def's indent)
            depth, j = 0, i
            while True:
                depth += lines[j].count("(") + lines[j].count("[")
                depth -= lines[j].count(")") + lines[j].count("]")
                if depth <= 0 or j + 1 == len(lines):
                    break
                j += 1
            body = lines[i : j + 1]
            for nxt in lines[j + 1 :]:
                if nxt.strip() and len(nxt) - len(nxt.lstrip()) <= indent:
                    break
                body.append(nxt)
            return "\n".join(body)
    return None


def equivalent_status(name: str, entry: dict[str, str]) -> bool:
    """True if mutant ``name`` still holds the entry's mutated line (the entry applies)."""
    source = mutant_source(name)
    return source is not None and entry["line"].strip() in {x.strip() for x in source.splitlines()}


def module_of(mutant: str, names: list[str]) -> str | None:
    """The configured module a mutant name belongs to (longest match)."""
    base = mutant.split(".x_")[0].split(".x\u01c1")[0]
    keys = [m for m in names if base == m or base.startswith(m + ".")]
    return max(keys, key=len) if keys else None


def results(names: list[str]) -> dict[str, dict[str, int | None]]:
    """mutant name -> exit code, per configured module, from mutmut's .meta files."""
    out: dict[str, dict[str, int | None]] = {m: {} for m in names}
    for meta in sorted(MUTANTS.glob("src/**/*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        for mutant, code in codes.items():
            module = module_of(mutant, names)
            if module is not None:
                out[module][mutant] = code
    return out


def unresolved(module: str) -> list[str]:
    """The mutants of ``module`` no earlier run killed (survived, no tests, not run), except
    the listed equivalents."""
    codes = results(modules())[module]
    equiv = equivalents()
    return sorted(
        m
        for m, c in codes.items()
        if c is None
        or (c in SURVIVED | NO_TESTS and not (m in equiv and equivalent_status(m, equiv[m])))
    )


def source_changed(module: str) -> bool:
    """True if a source file of ``module`` changed after its mutants' last results.

    mutmut then generates the mutants anew and renumbers those of a changed function: the
    names of the last run no longer name the same mutants (or miss new ones).
    """
    base = ROOT / "src" / Path(*module.split("."))
    files = [base.with_suffix(".py")] if base.with_suffix(".py").exists() else []
    files += sorted(base.rglob("*.py")) if base.is_dir() else []
    for src in files:
        meta = MUTANTS / src.relative_to(ROOT).with_name(src.name + ".meta")
        if not meta.exists() or src.stat().st_mtime > meta.stat().st_mtime:
            return True
    return False


def run(module: str, max_children: int, only_unresolved: bool = False) -> tuple[float, int]:
    """``mutmut run "<module>.*"`` (or the unresolved mutants by name); wall time (s), status."""
    cmd = [str(Path(sys.executable).with_name("mutmut")), "run"]
    if only_unresolved and source_changed(module):
        print(f"{module}: source changed since its last run: all its mutants", flush=True)
        only_unresolved = False
    names = unresolved(module) if only_unresolved else [f"{module}.*"]
    if not names:
        return 0.0, 0
    cmd += ["--max-children", str(max_children), *names]
    print(
        f"+ {' '.join(cmd[:5])} ... ({len(names)} names)"
        if only_unresolved
        else f"+ {' '.join(cmd)}",
        flush=True,
    )
    t0 = time.monotonic()
    rc = subprocess.call(cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.monotonic() - t0, rc


def table(names: list[str], times: dict[str, Any]) -> str:
    """The score table (markdown), with each module's last run time and load average."""
    lines = [
        "| module | killed | survived | no tests | not run | equivalent | total | score "
        "| run (s) | load |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    equiv = equivalents()
    for module, all_codes in results(names).items():
        codes = {
            m: c
            for m, c in all_codes.items()
            if not (m in equiv and c in SURVIVED | NO_TESTS and equivalent_status(m, equiv[m]))
        }
        n_equiv = len(all_codes) - len(codes)
        values = list(codes.values())
        killed = sum(1 for c in values if c in KILLED)
        survived = sum(1 for c in values if c in SURVIVED)
        no_tests = sum(1 for c in values if c in NO_TESTS)
        skipped = sum(1 for c in values if c in SKIPPED)
        not_run = sum(1 for c in values if c is None)
        other = len(values) - killed - survived - no_tests - skipped - not_run
        counted = len(values) - skipped - not_run
        score = f"{100 * killed / counted:.1f} %" if counted else "-"
        t = times.get(module, {})
        wall = f"{t['wall_s']:.0f}" if "wall_s" in t else "-"
        extra = f" ({other} suspicious)" if other else ""
        lines.append(
            f"| {module} | {killed} | {survived}{extra} | {no_tests} | {not_run} | {n_equiv} | "
            f"{len(values) - skipped} | {score} | {wall} | {t.get('loadavg', '-')} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("modules", nargs="*", help="modules to run (default: all configured)")
    parser.add_argument("--report", action="store_true", help="only print the last results")
    parser.add_argument(
        "--unresolved", action="store_true", help="run only the mutants no earlier run killed"
    )
    parser.add_argument("--max-children", type=int, default=2, help="parallel mutants")
    parser.add_argument("--min-score", type=float, default=90.0, help="percent per module")
    args = parser.parse_args(argv)
    names = modules()
    unknown = [m for m in args.modules if m not in names]
    if unknown:
        parser.error(f"not in [tool.hilbridge.mutation.tests]: {', '.join(unknown)}")
    times: dict[str, Any] = json.loads(TIMES.read_text()) if TIMES.exists() else {}
    if not args.report:
        for module in args.modules or names:
            wall, rc = run(module, args.max_children, args.unresolved)
            with open("/proc/loadavg") as f:
                load = " ".join(f.read().split()[:3])
            times[module] = {"wall_s": round(wall, 1), "rc": rc, "loadavg": load}
            MUTANTS.mkdir(exist_ok=True)
            TIMES.write_text(json.dumps(times, indent=2))
            if rc != 0:
                print(f"mutmut failed for {module} (exit {rc})", file=sys.stderr)
    print(table(names, times))
    equiv = equivalents()
    low = []
    for module, codes in results(names).items():
        applies = {m for m, c in codes.items() if m in equiv and equivalent_status(m, equiv[m])}
        counted = [
            c
            for m, c in codes.items()
            if c is not None and c not in SKIPPED and not (m in applies and c not in KILLED)
        ]
        killed = sum(1 for c in counted if c in KILLED)
        if counted and 100 * killed / len(counted) < args.min_score:
            low.append(module)
        survivors = sorted(
            m for m, c in codes.items() if c in SURVIVED | NO_TESTS and m not in applies
        )
        if survivors:
            print(f"\n{module}: {len(survivors)} not killed")
            for name in survivors:
                note = " (stale equivalent entry)" if name in equiv else ""
                print(f"  {name}{note}")
        killed_equiv = sorted(m for m in applies if codes[m] in KILLED)
        for name in killed_equiv:
            print(f"  {name}: listed as equivalent but killed: remove the entry")
    if low:
        print(f"\nbelow {args.min_score:g} %: {', '.join(low)}")
    return 1 if low else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
