"""Run every ``benchmarks/bench_*.py`` and rewrite the results table in ``benchmarks/README.md``.

Each script prints its own report and, at its end, one or more machine-readable lines
``RESULT {"benchmark": ..., "figure": ..., "baseline": ..., "ratio": ..., "goal": ..., "met": ...}``;
``--quick`` passes each script's ``QUICK_ARGS`` (a literal tuple of strings at module level, read
without importing the script). The table between ``<!-- run_all:begin -->`` and
``<!-- run_all:end -->`` is rewritten with every result and the machine it ran on; with
``--only``, the other scripts' rows are kept.

    .venv/bin/python benchmarks/run_all.py [--quick] [--only bench_score.py ...] [--no-write]

Exits 1 if a script fails or prints no RESULT line (its row says so).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import date
from pathlib import Path

HERE = Path(__file__).resolve().parent
BEGIN, END = "<!-- run_all:begin -->", "<!-- run_all:end -->"
HEADER = "| script | benchmark | figure | same-run baseline | ratio | goal | met | options | machine |"
RESULT_PREFIX = "RESULT "


@dataclass(frozen=True)
class Row:
    script: str
    benchmark: str
    figure: str
    baseline: str
    ratio: str
    goal: str
    met: str
    options: str
    machine: str

    def markdown(self) -> str:
        cells = [f"`{self.script}`", self.benchmark, self.figure, self.baseline, self.ratio, self.goal, self.met]
        cells += [self.options, self.machine]
        return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"


def quick_args(script: Path) -> tuple[str, ...] | None:
    """The script's ``QUICK_ARGS``, or None when it defines none."""
    for node in ast.parse(script.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(target, ast.Name) and target.id == "QUICK_ARGS" for target in node.targets
        ):
            value = ast.literal_eval(node.value)
            return tuple(str(item) for item in value)
    return None


def cpu_model_and_cores() -> tuple[str, int | None]:
    """The CPU's model name (from /proc/cpuinfo where there is one) and the cores this process may use."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return model, cores


def machine() -> str:
    """CPU model, usable cores and today's date."""
    model, cores = cpu_model_and_cores()
    return f"{model}, {cores} cores, {date.today().isoformat()}"


def run_script(script: Path, arguments: tuple[str, ...]) -> tuple[int, list[dict[str, object]], float]:
    """Run one script, echoing its output; return its exit status, its RESULT objects and its seconds."""
    print(f"== {script.name} {' '.join(arguments)}".rstrip(), flush=True)
    start = time.perf_counter()
    results: list[dict[str, object]] = []
    with subprocess.Popen(
        [sys.executable, str(script), *arguments],
        cwd=script.parent.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    ) as process:
        assert process.stdout is not None
        for line in process.stdout:
            print("   " + line.rstrip(), flush=True)
            if line.startswith(RESULT_PREFIX):
                results.append(json.loads(line[len(RESULT_PREFIX) :]))
    return process.returncode, results, time.perf_counter() - start


def rows_for(script: Path, status: int, results: list[dict[str, object]], options: str, where: str) -> list[Row]:
    if status != 0 or not results:
        reason = f"failed (exit {status})" if status != 0 else "printed no RESULT line"
        return [Row(script.name, reason, "", "", "", "", "no", options, where)]
    return [_row(script, result, options, where) for result in results]


def _row(script: Path, result: dict[str, object], options: str, where: str) -> Row:
    ratio, met = result.get("ratio"), result.get("met")
    return Row(
        script=script.name,
        benchmark=str(result.get("benchmark", script.stem)),
        figure=str(result.get("figure", "")),
        baseline=str(result.get("baseline", "")),
        ratio=f"{ratio:.2f}" if isinstance(ratio, (int, float)) else "",
        goal=str(result.get("goal", "")),
        met="yes" if met is True else "**no**" if met is False else "",
        options=options,
        machine=where,
    )


def kept_rows(text: str, rerun: set[str]) -> list[str]:
    """The current table's rows of scripts not run this time."""
    if BEGIN not in text or END not in text:
        return []
    table = text.split(BEGIN, 1)[1].split(END, 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    return [line for line in rows if line.split("`")[1] not in rerun]


def rewrite_readme(readme: Path, rows: list[Row], rerun: set[str]) -> None:
    text = readme.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{readme}: no {BEGIN} ... {END} markers; add them where the table goes")
    lines = sorted([*kept_rows(text, rerun), *(row.markdown() for row in rows)], key=lambda line: line.split("`")[1])
    separator = "|" + "---|" * HEADER.count(" | ") + "---|"
    table = "\n".join([HEADER, separator, *lines])
    before, rest = text.split(BEGIN, 1)
    after = rest.split(END, 1)[1]
    temporary = readme.with_name(f".{readme.name}.{os.getpid()}.partial")
    temporary.write_text(f"{before}{BEGIN}\n{table}\n{END}{after}", encoding="utf-8")
    os.replace(temporary, readme)


def main(argv: list[str] | None = None, folder: Path = HERE) -> int:
    """Run the benchmarks of ``folder`` and rewrite its README.md table; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Each script's QUICK_ARGS: small sizes, a few minutes.")
    parser.add_argument("--only", nargs="+", metavar="SCRIPT", help="Run only these scripts (e.g. bench_score.py).")
    parser.add_argument("--no-write", action="store_true", help="Print the table; leave README.md as it is.")
    arguments = parser.parse_args(argv)
    scripts = sorted(folder.glob("bench_*.py"))
    if arguments.only:
        unknown = set(arguments.only) - {script.name for script in scripts}
        if unknown:
            parser.error(f"no such benchmark: {', '.join(sorted(unknown))}")
        scripts = [script for script in scripts if script.name in arguments.only]
    where, rows, failed = machine(), [], False
    for script in scripts:
        quick = quick_args(script) if arguments.quick else ()
        if arguments.quick and quick is None:
            print(f"{script.name} defines no QUICK_ARGS: running it at full size", flush=True)
        options = f"--quick: {' '.join(quick)}" if quick else "full size"
        status, results, seconds = run_script(script, quick or ())
        print(f"   ({seconds:.0f} s)", flush=True)
        failed |= status != 0 or not results
        rows += rows_for(script, status, results, options, where)
    print("\n".join([HEADER, *(row.markdown() for row in rows)]))
    if not arguments.no_write:
        rewrite_readme(folder / "README.md", rows, {script.name for script in scripts})
        print(f"{folder / 'README.md'}: table rewritten")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
