"""Generation-2 motion programmes: what an operator does to a body over one session (v2 presets).

A programme is drawn per session from a rich space, and is a function of continuous time (like
v1's motion), so every sensor can sample it at its own clock. Each channel is a non-periodic
smooth random process: a cubic Hermite spline (local, C1) through Gaussian knots at jittered intervals of the
session's own time scale, saturated into [-1, 1] with ``tanh``. Knot times and values come from
their own seeded streams, so a scaled (shorter) session is a prefix of the full one.

What each session does (which contacts, where, which limbs move) is drawn from its **role**:
training and val sessions come from the same family; a test (v2) or compose (v3) session combines,
within the training range of every degree of freedom, things that no training session combines; an
interp session (v3) repeats the structure of one training session (its ``template``: the same
moving groups, contact kinds and quadrants) with a programme drawn from seeds of its own. The rules
are in ``docs/presets.md``; ``Programme.to_metadata()`` is the JSON stored per session.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "HELD_OUT_ROLES",
    "PROGRAMME_RULES",
    "ROLES",
    "TEST_ROLES",
    "HermiteSpline",
    "Programme",
    "ProgrammeRules",
    "Role",
    "SmoothProcess",
    "draw_programme",
]

Role = Literal["train", "val", "test", "interp", "compose"]
ProgrammeRules = Literal[2, 3]
PROGRAMME_RULES: tuple[ProgrammeRules, ...] = (2, 3)
ROLES: tuple[Role, ...] = ("train", "val", "test", "interp", "compose")
HELD_OUT_ROLES: tuple[Role, ...] = ("test", "compose")
"""Roles drawn by the held-out-combination rules: v2's test sessions and v3's compose sessions."""
TEST_ROLES: tuple[Role, ...] = ("test", "interp", "compose")
FloatArray = npt.NDArray[np.float64]

ZONES = ("front", "right", "back", "left")  # balloon quadrants; front faces the first Kinect (-y)
ZONE_AZIMUTH = {"front": 0.0, "right": np.pi / 2, "back": np.pi, "left": -np.pi / 2}
CONTACT_KINDS = ("palm", "fingertip", "tool")
TOY_GROUPS = ("arm_left", "arm_right", "leg_left", "leg_right", "head", "squeeze")


class SmoothProcess:
    """``dims`` smooth random signals in (-1, 1), non-periodic, with knots about every ``time_scale_s``."""

    def __init__(self, seed: list[int], dims: int, duration_s: float, time_scale_s: float) -> None:
        times_rng, values_rng = np.random.default_rng([*seed, 0]), np.random.default_rng([*seed, 1])
        count = int(np.ceil(duration_s / time_scale_s)) + 4
        gaps = time_scale_s * times_rng.uniform(0.7, 1.3, size=count)
        times = np.cumsum(gaps) - 2.0 * time_scale_s
        values = values_rng.standard_normal((count, dims))
        slopes = np.zeros_like(values)  # Catmull-Rom: each piece depends on its two neighbours only
        slopes[1:-1] = (values[2:] - values[:-2]) / (times[2:] - times[:-2])[:, None]
        self._spline = HermiteSpline(times, values, slopes)

    def __call__(self, time_s: float) -> FloatArray:
        return np.asarray(np.tanh(0.9 * self._spline(time_s)), dtype=np.float64)


class HermiteSpline:
    """scipy's ``CubicHermiteSpline(knots, values, slopes, axis=0)`` at one time, bit for bit: its piecewise
    polynomial coefficients computed with the same numpy operations, then its ``PPoly`` evaluation (the piece
    whose knot is the last at or before the time, the first or last piece beyond the ends, the last piece at the
    last knot; the sum 0.0 + c3 + c2 s + c1 s^2 + c0 s^3 in that order, the powers of s = time - knot as
    products). Without scipy: ``scipy.interpolate`` takes 1 to 2 s to import, in every simulation process."""

    def __init__(self, knots: FloatArray, values: FloatArray, slopes: FloatArray) -> None:
        self.knots = np.asarray(knots, dtype=np.float64)
        values = np.asarray(values, dtype=np.float64)
        slopes = np.asarray(slopes, dtype=np.float64)
        gaps = np.diff(self.knots)
        if len(self.knots) < 2 or not np.all(gaps > 0) or not np.all(np.isfinite(values)):
            raise ValueError("knots must be strictly increasing, at least two, with finite values")
        gaps = gaps.reshape(-1, 1)
        secant = np.diff(values, axis=0) / gaps
        cubic = (slopes[:-1] + slopes[1:] - 2 * secant) / gaps
        self.coefficients = np.stack((cubic / gaps, (secant - slopes[:-1]) / gaps - cubic, slopes[:-1], values[:-1]))

    def __call__(self, time_s: float) -> FloatArray:
        knots = self.knots
        x = float(time_s)
        if x != x:
            return np.full(self.coefficients.shape[2], np.nan)
        if x >= knots[-1]:
            piece = len(knots) - 2
        elif x < knots[0]:
            piece = 0
        else:
            piece = int(np.searchsorted(knots, x, side="right")) - 1
        s = x - float(knots[piece])
        c = self.coefficients[:, piece]
        total = np.zeros(c.shape[1]) + c[3] * 1.0 * 1.0
        power = 1.0 * s
        total = total + c[2] * power * 1.0
        power = power * s
        total = total + c[1] * power * 1.0
        power = power * s
        return np.asarray(total + c[0] * power * 1.0)


@dataclass(frozen=True)
class Channel:
    """One named group of degrees of freedom: ``offset + amplitude * process(t)``, clipped to [-1, 1]."""

    process: SmoothProcess
    amplitude: FloatArray
    offset: FloatArray

    def __call__(self, time_s: float) -> FloatArray:
        return np.asarray(np.clip(self.offset + self.amplitude * self.process(time_s), -1.0, 1.0))


@dataclass
class Programme:
    """One session's deformation programme: session-level draws (``params``) and smooth channels."""

    body: str
    role: Role
    time_scale_s: float
    params: dict[str, Any]
    channels: dict[str, Channel] = field(default_factory=dict)
    repeats: str | None = None  # interp: the id of the training session whose structure it repeats

    def at(self, time_s: float) -> dict[str, FloatArray]:
        """Every channel's value at ``time_s`` seconds into the session."""
        return {name: channel(time_s) for name, channel in self.channels.items()}

    def to_metadata(self) -> dict[str, Any]:
        """The JSON description stored in the session's metadata."""
        return {
            "generation": 2,
            "role": self.role,
            **({"repeats": self.repeats} if self.repeats is not None else {}),
            "process": "cubic Hermite spline through Gaussian knots at jittered intervals, tanh-saturated",
            "time_scale_s": round(self.time_scale_s, 4),
            **self.params,
            "channels": {
                name: {
                    "dims": len(channel.amplitude),
                    "amplitude": [round(float(value), 4) for value in channel.amplitude],
                    "offset": [round(float(value), 4) for value in channel.offset],
                }
                for name, channel in self.channels.items()
            },
        }


class _Drawer:
    """Builds one programme's channels, each from its own seeded stream."""

    def __init__(self, seed: int, session: int, duration_s: float, time_scale_s: float, draw: int = 0) -> None:
        self.seed, self.session, self.duration_s, self.time_scale_s = seed, session, duration_s, time_scale_s
        self.draw = draw
        self.channels: dict[str, Channel] = {}

    def add(self, name: str, amplitude: Any, offset: Any = 0.0, *, slowness: float = 1.0) -> None:
        amplitude = np.atleast_1d(np.asarray(amplitude, dtype=np.float64))
        offset = np.broadcast_to(np.asarray(offset, dtype=np.float64), amplitude.shape).copy()
        stream = [self.seed, 8, self.session, len(self.channels), *_redrawn(self.draw)]
        process = SmoothProcess(stream, len(amplitude), self.duration_s, self.time_scale_s * slowness)
        self.channels[name] = Channel(process, amplitude, offset)


def draw_programme(
    body: str,
    seed: int,
    session: int,
    role: Role,
    duration_s: float,
    template: Programme | None = None,
    *,
    rules: ProgrammeRules = 2,
    draw: int = 0,
) -> Programme:
    """Session ``session``'s programme for ``body``, drawn for its ``role`` (deterministic in the arguments).

    An ``interp`` session needs its ``template``, a training session's programme: it takes that session's
    structure (``params``: moving groups, contact kinds and quadrants, contact zone, bend regime and lateral side)
    and draws everything else from its own seeds. ``rules`` 3 is finger-v3's family (the lateral bend's side tied
    to the bend regime); the toy and the balloon draw the same under 2 and 3. ``draw`` > 0 draws the session
    again from other seeds (a preset's ``interp_draw``, where the first draw's interp part leaked).
    """
    if (role == "interp") != (template is not None):
        raise ValueError("an interp session, and only one, repeats a training session: give its template")
    rng = np.random.default_rng([seed, 9, session, *_redrawn(draw)])
    time_scale = float(rng.uniform(1.0, 2.5))
    drawer = _Drawer(seed, session, max(duration_s, 1.0), time_scale, draw)
    structure = None if template is None else template.params
    finger = _finger_v3 if rules == 3 else _finger
    params = {"balloon": _balloon, "toy": _toy, "finger": finger}[body](rng, role, session, drawer, structure)
    return Programme(body, role, time_scale, params, drawer.channels)


def _balloon(
    rng: np.random.Generator, role: Role, session: int, drawer: _Drawer, structure: dict[str, Any] | None
) -> dict[str, Any]:
    """1 to 3 contacts; training and val keep a session's contacts on one half (two adjacent quadrants),
    with at most two contact kinds; a held-out session presses from opposite quadrants, with all three kinds;
    an interp session has its template's contacts (kinds and quadrants)."""
    held_out = role in HELD_OUT_ROLES
    count = int(rng.integers(2, 4)) if held_out else int(rng.integers(1, 4))
    first = int(rng.integers(0, 4))
    pair = [int(kind) for kind in rng.choice(len(CONTACT_KINDS), size=2, replace=False)]
    if role == "train":  # training covers every count, quadrant and kind: the session's index cycles them
        count, first, pair = 1 + session % 3, session % 4, [session % 3, (session + 1) % 3]
    if structure is not None:
        zones = [str(contact["zone"]) for contact in structure["contacts"]]
        kinds = [str(contact["kind"]) for contact in structure["contacts"]]
        count = len(zones)
    elif held_out:
        zones = [ZONES[(first + 2 * (index % 2)) % 4] for index in range(count)]  # across the balloon
        kinds = [CONTACT_KINDS[(session + index) % 3] for index in range(count)]
        if count == 3:
            kinds = list(rng.permutation(CONTACT_KINDS))
    else:
        half = (ZONES[first], ZONES[(first + 1) % 4])
        zones = [half[int(rng.integers(0, 2))] for _ in range(count)]
        picks = [index % 2 if role == "train" else int(rng.integers(0, 2)) for index in range(count)]
        kinds = [CONTACT_KINDS[pair[pick]] for pick in picks]
    contacts = []
    for zone, kind in zip(zones, kinds, strict=True):
        contacts.append(
            {
                "kind": str(kind),
                "zone": zone,
                "home_azimuth": round(ZONE_AZIMUTH[zone] + float(rng.uniform(-0.6, 0.6)), 4),
                "home_elevation": round(float(rng.uniform(-0.35, 0.9)), 4),
                "slide_rad": round(float(rng.uniform(0.1, 0.6)), 4),
                "max_depth_fraction": round(float(rng.uniform(0.12, 0.30)), 4),
                "duty": round(float(rng.uniform(0.2, 0.7)), 4),
            }
        )
    drawer.add("press", [1.0] * count, [contact["duty"] for contact in contacts])
    drawer.add("slide", [1.0] * (2 * count), slowness=2.5)
    drawer.add("squash", [float(rng.uniform(0.3, 1.0))], slowness=2.0)
    return {"contacts": contacts, "squash_axis": [round(float(v), 4) for v in _unit(rng, up_bias=2.0)]}


def _toy(
    rng: np.random.Generator, role: Role, session: int, drawer: _Drawer, structure: dict[str, Any] | None
) -> dict[str, Any]:
    """Training and val move two or three of the six groups through their full range (the rest hold still,
    drifting a little); a held-out session moves five or six groups at once; an interp session moves its
    template's groups."""
    size = (6 if session % 2 == 0 else 5) if role in HELD_OUT_ROLES else int(rng.integers(2, 4))
    order = [int(group) for group in rng.permutation(len(TOY_GROUPS))]
    if role == "train":  # training covers every group: the session's index picks two groups first
        first = [session % len(TOY_GROUPS), (session + 4) % len(TOY_GROUPS)]
        order = first + [group for group in order if group not in first]
    active = sorted(TOY_GROUPS[group] for group in order[:size])
    if structure is not None:
        active = [str(group) for group in structure["active"]]
    rest = 0.12
    for limb in TOY_GROUPS[:4]:
        dims = 4 if limb.startswith("arm") else 3  # arms: swing, raise, twist, bend; legs: swing, spread, bend
        drawer.add(limb, [1.0 if limb in active else rest] * dims)
    drawer.add("head", [0.9 if "head" in active else rest] * 3)  # nod, turn, tilt
    drawer.add("squeeze", [1.0 if "squeeze" in active else rest] * 3, slowness=0.8)  # torso x, torso y, head
    drawer.add("held", [1.0] * 6, slowness=2.0)  # the whole toy held and turned by hand
    return {"active": active, "still_amplitude": rest}


def _finger(
    rng: np.random.Generator, role: Role, session: int, drawer: _Drawer, structure: dict[str, Any] | None
) -> dict[str, Any]:
    """Training and val: a contact on the proximal half with any bend, or on the distal half of a little-bent
    finger; a held-out session presses the distal half of a strongly bent, twisted finger; an interp session
    has its template's contact zone and bend regime."""
    family = [("proximal", "strong"), ("distal", "mild"), ("proximal", "mild")]
    drawn = family[int(rng.integers(0, 3))]
    zone, regime = ("distal", "strong") if role in HELD_OUT_ROLES else family[session % 3] if role == "train" else drawn
    if structure is not None:
        zone, regime = str(structure["contact_zone"]), str(structure["bend_regime"])
    low, high = (0.45, 1.0) if regime == "strong" else (0.0, 0.55)
    drawer.add("pressure", [high - low], [high + low - 1.0])  # (value + 1) / 2 spans [low, high]
    drawer.add("twist", [float(rng.uniform(0.5, 1.0))], slowness=1.5)
    drawer.add("lateral", [float(rng.uniform(0.3, 1.0))], slowness=1.5)
    along = (0.2, 0.55) if zone == "proximal" else (0.55, 0.95)
    drawer.add("contact", [1.0, 1.0, 1.0], [float(rng.uniform(0.0, 0.5)), 0.0, 0.0])  # press, along, around
    return {
        "contact_zone": zone,
        "bend_regime": regime,
        "pressure_range": [low, high],
        "contact_along_range": list(along),
        "contact_side_rad": round(float(rng.uniform(-1.2, 1.2)), 4),
    }


FINGER_V3_LATERAL_SIDE = {"mild": -1, "strong": 1}
"""finger-v3: training bends a little-bent finger to its left (-y, lateral < 0) and a strongly bent one to its
right; a compose session swaps them, so its nearest training frame matches its bend or its side, not both."""


def _finger_v3(
    rng: np.random.Generator, role: Role, session: int, drawer: _Drawer, structure: dict[str, Any] | None
) -> dict[str, Any]:
    """finger-v3: v2's contact zones and bend regimes, with the lateral bend's side tied to the regime in training
    and val (``FINGER_V3_LATERAL_SIDE``); a compose session takes the other side: even sessions press the distal
    half of a strongly bent finger bent left (v2's held-out contact), odd ones a little-bent finger bent right."""
    family = [("proximal", "strong"), ("distal", "mild"), ("proximal", "mild")]
    drawn = family[int(rng.integers(0, 3))]
    zone, regime = family[session % 3] if role == "train" else drawn
    side = FINGER_V3_LATERAL_SIDE[regime]
    if role in HELD_OUT_ROLES:
        zone, regime = ("distal", "strong") if session % 2 == 0 else (drawn[0], "mild")
        side = -FINGER_V3_LATERAL_SIDE[regime]
    if structure is not None:
        zone, regime, side = str(structure["contact_zone"]), str(structure["bend_regime"]), structure["lateral_side"]
    low, high = (0.45, 1.0) if regime == "strong" else (0.0, 0.55)
    drawer.add("pressure", [high - low], [high + low - 1.0])  # (value + 1) / 2 spans [low, high]
    drawer.add("twist", [float(rng.uniform(0.5, 1.0))], slowness=1.5)
    reach = float(rng.uniform(0.6, 1.0))
    drawer.add("lateral", [reach / 2.0], [side * reach / 2.0], slowness=1.5)  # between 0 and side * reach
    along = (0.2, 0.55) if zone == "proximal" else (0.55, 0.95)
    drawer.add("contact", [1.0, 1.0, 1.0], [float(rng.uniform(0.0, 0.5)), 0.0, 0.0])  # press, along, around
    return {
        "contact_zone": zone,
        "bend_regime": regime,
        "lateral_side": int(side),
        "pressure_range": [low, high],
        "contact_along_range": list(along),
        "contact_side_rad": round(float(rng.uniform(-1.2, 1.2)), 4),
    }


def _redrawn(draw: int) -> list[int]:
    """The extra seed words of a redraw: none for the first draw, so that it keeps its published streams."""
    return [] if draw == 0 else [draw]


def _unit(rng: np.random.Generator, up_bias: float = 0.0) -> FloatArray:
    vector = rng.standard_normal(3) + np.array([0.0, 0.0, up_bias])
    return np.asarray(vector / np.linalg.norm(vector))
