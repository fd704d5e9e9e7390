"""Which group a board is shown in, in what order, and the one sentence that says what each preset's board tests.

The page and the Markdown show the current benchmark first: one group per v3 body (``toy-v3``,
``balloon-v3``, ``finger-v3``), each with its ``interp`` and ``compose`` boards. Then ``v2``, then
``legacy`` (every v1 board and every ``softprop-metrics/1.0`` board, of any preset), then ``other``
(boards on datasets that are no preset). A board is a preset's when its split is that preset's
official one (``<preset>-official``, or ``<preset>-<board>`` for v3) and its dataset is the preset's
simulation (``sim-<body>-seed<seed>``): the names ``split --preset`` and ``simulate --preset`` give.

``BOARD_TESTS`` holds, beside each preset's boards (``simulate.presets.PRESETS``, ``Preset.boards``),
the sentence the page prints under the board's title, with its section of docs/presets.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from softprop_data.leaderboard.ranking import Board
from softprop_data.leaderboard.versions import version_order
from softprop_data.simulate.presets import PRESETS, Preset

__all__ = ["BOARD_TESTS", "PRESETS_DOC", "BoardTest", "Group", "board_preset", "board_test", "grouped"]

PRESETS_DOC = "../docs/presets.md"
"""docs/presets.md from the published page (``leaderboard/index.html`` and ``leaderboard/README.md``)."""


@dataclass(frozen=True)
class BoardTest:
    sentence: str  # what the board tests, one sentence
    anchor: str  # its section of docs/presets.md

    @property
    def link(self) -> str:
        return f"{PRESETS_DOC}#{self.anchor}"


_V1 = BoardTest(
    "A held-out session (s04) drawn like training: a new person's manipulation of the same body.",
    "benchmark-presets",
)
_INTERP = BoardTest(
    "New sessions drawn like training: each test session repeats a training session's structure with a "
    "programme of its own, the paper's question.",
    "the-v3-presets",
)
_BALLOON_COMPOSE = (
    "Held-out combinations: squeezes across the balloon from opposite quadrants, where training keeps its contacts "
    "on one half."
)  # v3's compose sessions follow v2's rules
BOARD_TESTS: dict[tuple[str, str], BoardTest] = {
    ("toy-v1", "official"): _V1,
    ("balloon-v1", "official"): _V1,
    ("finger-v1", "official"): _V1,
    ("toy-v2", "official"): BoardTest(
        "Held-out combinations: five or six of the toy's groups move at once, where training moves two or three.",
        "what-a-test-session-holds-out",
    ),
    ("balloon-v2", "official"): BoardTest(
        _BALLOON_COMPOSE,
        "what-a-test-session-holds-out",
    ),
    ("finger-v2", "official"): BoardTest(
        "Held-out combinations: a strongly bent, twisted finger pressed on its distal half, where training presses "
        "the distal half of a little-bent finger only.",
        "what-a-test-session-holds-out",
    ),
    ("toy-v3", "interp"): _INTERP,
    ("toy-v3", "compose"): BoardTest(
        "Held-out combinations: five or six of the toy's groups move at once, where every training session moves "
        "two or three.",
        "the-v3-presets",
    ),
    ("balloon-v3", "interp"): _INTERP,
    ("balloon-v3", "compose"): BoardTest(
        _BALLOON_COMPOSE,
        "the-v3-presets",
    ),
    ("finger-v3", "interp"): _INTERP,
    ("finger-v3", "compose"): BoardTest(
        "Held-out combinations: a bend paired with the other side's lateral bend, where training ties each bend "
        "to one side.",
        "the-v3-presets",
    ),
}
"""(preset, board) to what it tests; ``official`` is a v1 or v2 preset's one board."""

_BOARD_ORDER = {"interp": 0, "compose": 1, "official": 2}


@dataclass(frozen=True)
class Group:
    """Boards shown together: ``key`` is ``toy-v3``..., ``v2``, ``legacy`` or ``other``."""

    key: str
    boards: list[Board]

    @property
    def current(self) -> bool:
        """A group of the current benchmark (v3)."""
        return self.key.endswith("-v3")

    @property
    def legacy(self) -> bool:
        return self.key == "legacy"


def board_preset(board: Board) -> tuple[Preset, str] | None:
    """(the preset, ``interp``/``compose``/``official``) of a preset's official board, else None."""
    for preset in PRESETS.values():
        names = list(preset.boards) if preset.generation >= 3 else ["official"]
        for name in names:
            if board.split_name == f"{preset.name}-{name}" and board.dataset_name == _dataset_name(preset):
                return preset, name
    return None


def _dataset_name(preset: Preset) -> str:
    return f"sim-{preset.body}-seed{preset.seed}"


def board_test(board: Board) -> BoardTest | None:
    """What the board tests, where it is a preset's."""
    found = board_preset(board)
    return None if found is None else BOARD_TESTS.get((found[0].name, found[1]))


def _group_key(board: Board) -> str:
    found = board_preset(board)
    if board.legacy or (found is not None and found[0].generation == 1):
        return "legacy"
    if found is None:
        return "other"
    return found[0].name if found[0].generation >= 3 else "v2"


def _order(board: Board) -> tuple[object, ...]:
    found = board_preset(board)
    presets = list(PRESETS)
    preset_place = presets.index(found[0].name) if found is not None else len(presets)
    board_place = _BOARD_ORDER.get(found[1], 3) if found is not None else 3
    newest = tuple(-number for number in version_order(board.metric_version))
    return (preset_place, board_place, newest, board.dataset_name, board.split_name, board.part, board.key)


def grouped(made: Sequence[Board]) -> list[Group]:
    """The boards in their groups, in the page's order: v3 bodies, v2, legacy, other; empty groups left out."""
    keys = [preset.name for preset in PRESETS.values() if preset.generation >= 3] + ["v2", "legacy", "other"]
    groups = {key: [board for board in made if _group_key(board) == key] for key in keys}
    return [Group(key, sorted(boards, key=_order)) for key, boards in groups.items() if boards]
