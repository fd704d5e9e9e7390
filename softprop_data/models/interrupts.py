"""What a Ctrl-C leaves behind ``train`` and ``ablate``, said truthfully, and said without a second one cutting in.

``train``'s first Ctrl-C finishes the step and saves ``last.pt`` (``TrainingInterrupted``); a second one, or one
before the loop, stops at once (``KeyboardInterrupt``), and ``last.pt`` then stands as its last checkpoint left it
(it is written atomically). ``ablate`` leaves its settings' run folders, which the same command resumes. The lines
below are built from what is on disk, and ``interrupts_held`` keeps a further Ctrl-C from replacing them with
one that is not true.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from softprop_data.models.checkpoint import RUN_FILE
from softprop_data.models.loop import TrainingInterrupted
from softprop_data.models.train import RUN_OUTPUTS

__all__ = ["ablation_interrupted_line", "interrupts_held", "train_interrupted_line"]

RUN_PREFIXES = ("image_res-", "latent-")
"""``ablate`` trains each setting of its two tables into ``OUTPUT/<table>-<setting>/``."""


def train_interrupted_line(run_dir: Path, stopped: BaseException) -> str:
    """The one line for a Ctrl-C that stopped ``train`` into ``run_dir``: the loop's own after the first one,
    else what the folder keeps and what to do with it."""
    if isinstance(stopped, TrainingInterrupted):
        return str(stopped)
    if (run_dir / "last.pt").is_file():
        return (
            f"{run_dir}: interrupted at once; last.pt stands, the run as of its last checkpoint (the steps after it "
            "are lost): continue it with the same train command and --resume"
        )
    left = [name for name in RUN_OUTPUTS if (run_dir / name).exists()]
    if not left:
        return f"{run_dir}: interrupted at once, before the first checkpoint; nothing was written"
    return (
        f"{run_dir}: interrupted at once, before the first checkpoint; {', '.join(left)} stay, but no last.pt to "
        "resume from: run the same train command again (without --resume) to start over"
    )


def ablation_interrupted_line(output: Path) -> str:
    """The one line for a Ctrl-C that stopped ``ablate`` into ``output``: the run folders that stay, and how to
    resume them (the same command again) or drop them."""
    runs = _run_folders(output)
    if not runs:
        return f"{output}: interrupted before any setting's run folder was written; nothing was written"
    resumable = [run for run in runs if (output / run / RUN_FILE).is_file()]
    kept = ", ".join(f"{run}/" for run in runs)
    how = "resume" if resumable else "start again"
    return (
        f"{output}: interrupted; its run folders stay ({kept}): run the same ablate command again to {how} them "
        f"(a setting already scored is not trained again), or delete {output} to start over"
    )


def _run_folders(output: Path) -> list[str]:
    """The settings' run folders under ``output`` that hold something."""
    if not output.is_dir():
        return []
    return sorted(
        folder.name
        for folder in output.iterdir()
        if folder.is_dir() and folder.name.startswith(RUN_PREFIXES) and any(folder.iterdir())
    )


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Ignore SIGINT inside (in the main thread), so that the line saying what a Ctrl-C left is printed whole
    and true; the handler before is restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
