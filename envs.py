"""A 2D block-and-letter tabletop world standing in for LoHoRavens (EVLP paper, App. D, table `tab:env`).

Top-down table, world coordinates in [0, 1]^2 (x right, y down: "top" = small y). pymunk (zero gravity)
settles objects that share a level; a Ravens-style suction pick-and-place primitive moves one object per
step. Rendering is crisp on the pixel grid (no anti-aliasing) so an image tokenizer sees a finite patch
vocabulary, and letters are drawn with a 5x7 bitmap font so they stay legible at 64x64.

The 20 tasks of the paper live in `TASKS` (name -> `Task`), grouped in the 6 result `FAMILIES`. Each has a
scene sampler, a success predicate over `state()`, a progress measure and an oracle that works from any
reachable state. Language actions share one grammar:

    pick the {object} and place it {on|in|at} the {target}      |      done

References: LoHoRavens (Zhang et al., 2023), Ravens / Transporter (Zeng et al., 2020), gym-pusht.
"""
import argparse
import io
import os
import re
import time
import zipfile
from dataclasses import dataclass, field
from typing import Callable, Optional

import cv2
import gymnasium as gym
import numpy as np
import pymunk

# ----------------------------------------------------------------------------- world constants

COLORS = {  # Ravens' palette (RGB)
    "blue": (78, 121, 167), "red": (255, 87, 89), "green": (89, 169, 79), "orange": (242, 142, 43),
    "yellow": (237, 201, 72), "purple": (176, 122, 161), "pink": (255, 157, 167), "cyan": (118, 183, 178),
    "brown": (156, 117, 95), "gray": (186, 176, 172),
}
PRIMARY = ("red", "blue", "yellow")
BACKGROUND = (40, 40, 40)
MARKING = (150, 150, 150)
INK = (16, 16, 16)
SIZES = {"small": 5 / 64, "big": 7 / 64}  # block side; chosen to land on whole pixels at 64 px
TILE = 9 / 64                               # letter tile side
BOWL_R = 5.5 / 64                           # bowl ring radius; a block whose place point is inside is "in the bowl"
ZONE = 15 / 64                              # zone side
STAY_TOL = 0.03                             # an object "stays put" if it moved less than this
MARGIN = 0.012                              # clearance the oracle keeps around objects when it picks a free spot
MAX_OBJECTS = 12                            # movable objects a scene may hold (the samplers draw at most 10)

THIRD = 1 / 3
CELLS = {  # the table as a 3x3 grid: (x0, y0, x1, y1)
    f"{rn} {cn}": (c * THIRD, r * THIRD, (c + 1) * THIRD, (r + 1) * THIRD)
    for r, rn in enumerate(("top", "middle", "bottom")) for c, cn in enumerate(("left", "middle", "right"))
}
CELLS = {  # rename to the words the paper's instructions use: corners, sides (edge-middle cells), center
    {"middle middle": "center", "top middle": "top side", "bottom middle": "bottom side",
     "middle left": "left side", "middle right": "right side"}.get(k, k + " corner"): v for k, v in CELLS.items()
}
AREAS = {"top area": (0, 0, 1, THIRD), "bottom area": (0, 2 * THIRD, 1, 1),
         "left area": (0, 0, THIRD, 1), "right area": (2 * THIRD, 0, 1, 1)}
CORNERS = tuple(k for k in CELLS if k.endswith("corner"))
SIDES = ("top side", "bottom side", "left side", "right side")
N_SLOTS = 6
SLOTS = {f"slot {k + 1}": (0.05 + 0.15 * k, 0.82, 0.2 + 0.15 * k, 0.97) for k in range(N_SLOTS)}
BLANK = {"blank space": (0.6, 0.04, 0.96, 0.36)}
PARK_ORDER = ("center", "top side", "right side", "left side", "bottom side") + CORNERS
_FIXED_SIDE = {"letter": TILE, "bowl": 2 * BOWL_R, "zone": ZONE}   # every side but a block's

# ----------------------------------------------------------------------------- letters

_FONT_ROWS = """
A .###. #...# #...# ##### #...# #...# #...#
B ####. #...# #...# ####. #...# #...# ####.
C .###. #...# #.... #.... #.... #...# .###.
D ####. #...# #...# #...# #...# #...# ####.
E ##### #.... #.... ####. #.... #.... #####
F ##### #.... #.... ####. #.... #.... #....
G .###. #...# #.... #.### #...# #...# .####
H #...# #...# #...# ##### #...# #...# #...#
I .###. ..#.. ..#.. ..#.. ..#.. ..#.. .###.
J ..### ...#. ...#. ...#. ...#. #..#. .##..
K #...# #..#. #.#.. ##... #.#.. #..#. #...#
L #.... #.... #.... #.... #.... #.... #####
M #...# ##.## #.#.# #.#.# #...# #...# #...#
N #...# #...# ##..# #.#.# #..## #...# #...#
O .###. #...# #...# #...# #...# #...# .###.
P ####. #...# #...# ####. #.... #.... #....
Q .###. #...# #...# #...# #.#.# #..#. .##.#
R ####. #...# #...# ####. #.#.. #..#. #...#
S .#### #.... #.... .###. ....# ....# ####.
T ##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#..
U #...# #...# #...# #...# #...# #...# .###.
V #...# #...# #...# #...# #...# .#.#. ..#..
W #...# #...# #...# #.#.# #.#.# #.#.# .#.#.
X #...# #...# .#.#. ..#.. .#.#. #...# #...#
Y #...# #...# .#.#. ..#.. ..#.. ..#.. ..#..
Z ##### ....# ...#. ..#.. .#... #.... #####
"""
FONT = {ln[0]: np.array([[c == "#" for c in row] for row in ln[2:].split()]) for ln in _FONT_ROWS.strip().splitlines()}
LETTERS = "".join(FONT)
VOWELS = set("AEIOU")
SYMMETRIC = {  # letter shapes symmetric about a vertical axis, a horizontal axis, and a point (rotation by 180)
    "vertical": set("AHIMOTUVWXY"), "horizontal": set("BCDEHIKOX"), "central": set("HINOSXZ")}
WORDS = {
    "longest": ("ART", "BAG", "CAT", "DOG", "EAR", "HAT", "MAP", "PEN", "RUN", "SUN", "TEA", "BIRD", "CAKE",
                "FISH", "GOLD", "LAMP", "MILK", "ROSE", "TREE", "WIND", "BREAD", "CHAIR", "HORSE", "LEMON",
                "PLANT", "SMILE", "TIGER", "GARDEN", "PLANET", "MARKET", "WINTER", "SILVER"),
    "conference": ("ICML", "ICLR", "CVPR", "ECCV", "ICCV", "AAAI", "IJCAI", "KDD", "ACL", "NIPS", "UAI"),
    "transport": ("CAR", "BUS", "TAXI", "TRAIN", "BIKE", "SHIP", "BOAT", "PLANE", "TRAM", "VAN", "JEEP", "TRUCK"),
}


def formable(word, letters):
    """Whether `word` can be spelled with the multiset `letters`."""
    pool = list(letters)
    for ch in word:
        if ch not in pool:
            return False
        pool.remove(ch)
    return True

# ----------------------------------------------------------------------------- language


class GroundingError(ValueError):
    """Action text that does not parse, or names something that is not on the table."""


ACTION_RE = re.compile(r"^pick the (?P<obj>[a-z]+ [a-z]+ [a-zA-Z]+) and place it (?P<prep>on|in|at) the (?P<tgt>.+)$")
REGIONS = {**CELLS, **AREAS, **SLOTS, **BLANK}


def preposition(target):
    if target.endswith("block"):
        return "on"
    return "at" if target.endswith(("corner", "center", "side")) or target.startswith("slot") else "in"


def action_text(obj_name, target):
    return f"pick the {obj_name} and place it {preposition(target)} the {target}"


def _vocab():
    """Every word the planner reads or writes: the action grammar plus all instruction templates."""
    words = set("pick the and place it on in at done block letter bowl zone space".split())
    words |= set(COLORS) | set(SIZES) | set(LETTERS)
    for name in list(REGIONS) + [re.sub(r"{\w+}", " ", t.template) for t in TASKS.values()]:
        words |= set(name.split())
    for t in TASKS.values():
        for k, vals in t.fields.items():
            if not k.startswith("_"):
                words |= {w for v in vals for w in v.split()}
    return sorted(words)

# ----------------------------------------------------------------------------- objects and tasks


@dataclass
class Obj:
    kind: str                       # block | letter | bowl | zone
    color: str
    x: float
    y: float
    size: str = ""                  # small | big (blocks)
    letter: str = ""                # A-Z (letter tiles)
    level: int = 0                  # 0 = on the table; +1 per block underneath
    support: Optional[int] = None   # index of the block this one rests on
    container: Optional[int] = None  # index of the bowl this one sits in

    @property
    def side(self):   # the physics loop reads it ~70 times per step: no dict built per call
        return SIZES.get(self.size) if self.kind == "block" else _FIXED_SIDE[self.kind]

    @property
    def name(self):
        return {"block": f"{self.size} {self.color} block", "letter": f"{self.color} letter {self.letter}",
                "bowl": f"{self.color} bowl", "zone": f"{self.color} zone"}[self.kind]

    @property
    def order(self):
        """The oracle's tie-break, read off the image: big before small, then palette order, then A-Z
        (so the expert's choice is a function of what a planner sees, not of hidden object indices)."""
        return self.size != "big", list(COLORS).index(self.color), self.letter

    @property
    def movable(self):
        return self.kind in ("block", "letter")


@dataclass
class Goal:
    """What success means, in one of three shapes (filled in by the task's sampler)."""
    kind: str                                            # stack | place | spell
    named: list = field(default_factory=list)            # objects the instruction names (may move)
    towers: list = field(default_factory=list)           # stack: groups of object indices, one tower each
    alternate: bool = False                              # stack: colors must alternate up the tower
    left: bool = False                                   # stack: the tower stands in the left area
    targets: dict = field(default_factory=dict)          # place: object index -> allowed target names
    word: str = ""                                       # spell: the letters slot 1.. must hold
    park_avoid: tuple = ()                               # regions the oracle must not park objects in


@dataclass(frozen=True)
class Task:
    name: str
    family: str
    template: str                                         # instruction with {fields}
    sampler: Callable                                     # (rng, fields) -> (objects, goal)
    fields: dict = field(default_factory=dict)            # field -> choices
    markings: tuple = ()                                  # fixed drawings: "slots", "blank"

# ----------------------------------------------------------------------------- scene sampling


class _Scene:
    """Rejection-sample object positions that do not overlap each other or the fixed markings."""

    def __init__(self, rng, keepout=()):
        self.rng, self.objs, self.keepout = rng, [], [tuple(r) for r in keepout]

    def _free(self, x, y, half):
        for (x0, y0, x1, y1) in self.keepout:
            if x + half > x0 and x - half < x1 and y + half > y0 and y - half < y1:
                return False
        for o in self.objs:
            h = (BOWL_R + 0.01) if o.kind == "bowl" else o.side / 2
            if abs(o.x - x) < half + h + MARGIN and abs(o.y - y) < half + h + MARGIN:
                return False
        return True

    def add(self, kind, color, inside=None, outside=(), **kw):
        """Place a new object whose center lies in rect `inside` and in none of the rects `outside`."""
        half = BOWL_R if kind == "bowl" else (SIZES[kw["size"]] if kind == "block" else TILE if kind == "letter" else ZONE) / 2
        x0, y0, x1, y1 = inside or (0, 0, 1, 1)
        for _ in range(300):
            x = self.rng.uniform(max(x0, half + 0.01), min(x1, 1 - half - 0.01))
            y = self.rng.uniform(max(y0, half + 0.01), min(y1, 1 - half - 0.01))
            if any(_inside(x, y, r) for r in outside) or not self._free(x, y, half):
                continue
            self.objs.append(Obj(kind, color, x, y, **kw))
            return len(self.objs) - 1
        raise _Resample

    def blocks(self, colors_sizes, **kw):
        return [self.add("block", c, size=s, **kw) for c, s in colors_sizes]


class _Resample(Exception):
    pass


def _inside(x, y, rect):
    x0, y0, x1, y1 = rect
    return x0 <= x < x1 and y0 <= y < y1


def _unique_blocks(rng, n, colors=tuple(COLORS), sizes=tuple(SIZES)):
    """n distinct (color, size) pairs, so every block has a unique name."""
    pairs = [(c, s) for c in colors for s in sizes]
    return [pairs[i] for i in rng.choice(len(pairs), n, replace=False)]


def _unique_tiles(rng, letters):
    """Give each letter a color so that no two tiles share (color, letter)."""
    used, out = set(), []
    for ch in letters:
        colors = [c for c in COLORS if (c, ch) not in used]
        c = colors[rng.integers(len(colors))]
        used.add((c, ch))
        out.append((ch, c))
    return out


def _stack_sampler(group_fn, alternate=False, left=False):
    def sample(rng, f):
        pairs, groups = group_fn(rng)
        sc = _Scene(rng)
        outside = [AREAS["left area"]] if left else []
        idx = sc.blocks(pairs, outside=outside)
        named = [i for g in groups for i in g]
        goal = Goal("stack", named=[idx[i] for i in named], towers=[[idx[i] for i in g] for g in groups],
                    alternate=alternate, left=left, park_avoid=("left area",) if left else ())
        return sc.objs, goal
    return sample


def _groups_all(rng):
    n = rng.integers(3, 7)
    return _unique_blocks(rng, n), [list(range(n))]


def _groups_same_size(rng):
    nb, ns = rng.integers(2, 5), rng.integers(2, 5)
    big = _unique_blocks(rng, nb, sizes=("big",))
    small = _unique_blocks(rng, ns, sizes=("small",))
    return big + small, [list(range(nb)), list(range(nb, nb + ns))]


def _groups_alternate(rng):
    c1, c2 = rng.choice(list(COLORS), 2, replace=False)
    pairs = [(c1, "small"), (c2, "small"), (c1, "big"), (c2, "big")]
    return pairs, [[0, 1, 2, 3]]


def _groups_primary(rng):
    n, m = rng.integers(2, 6), rng.integers(1, 4)
    prim = _unique_blocks(rng, n, colors=PRIMARY)
    other = _unique_blocks(rng, m, colors=[c for c in COLORS if c not in PRIMARY])
    return prim + other, [list(range(n))]


def _place_sampler(build):
    """`build(rng, f, scene) -> (named, targets)`: targets maps object index -> allowed target names."""
    def sample(rng, f):
        sc = _Scene(rng, keepout=f.get("_keepout", ()))
        named, targets, avoid = build(rng, f, sc)
        return sc.objs, Goal("place", named=named, targets=targets, park_avoid=avoid)
    return sample


def _all_to_area(rng, f, sc):
    n = rng.integers(2, 11)
    idx = sc.blocks(_unique_blocks(rng, n), outside=[AREAS[f["area"]]])
    return idx, {i: [f["area"]] for i in idx}, (f["area"],)


def _color_to_zone(rng, f, sc):
    zone = sc.add("zone", f["zcolor"])
    idx = sc.blocks([(f["color"], "small"), (f["color"], "big")], outside=[_zone_rect(sc.objs[zone])])
    others = _unique_blocks(rng, rng.integers(2, 5), colors=[c for c in COLORS if c != f["color"]])
    sc.blocks(others, outside=[_zone_rect(sc.objs[zone])])
    return idx, {i: [f"{f['zcolor']} zone"] for i in idx}, ()


def _area_to_area(rng, f, sc):
    src, dst = AREAS[f["src"]], AREAS[f["dst"]]
    idx = sc.blocks(_unique_blocks(rng, rng.integers(2, 6)), inside=src)
    named = set(idx)
    for c, s in _unique_blocks(rng, 8):
        if len(sc.objs) >= len(idx) + rng.integers(1, 4) or (c, s) in {(o.color, o.size) for o in sc.objs}:
            continue
        sc.add("block", c, size=s, outside=[src, dst])
    return sorted(named), {i: [f["dst"]] for i in named}, (f["dst"], f["src"])


def _sides_to_corners(rng, f, sc):
    pairs = _unique_blocks(rng, rng.integers(2, 7) + 2)
    n_named = max(2, len(pairs) - 2)
    idx = [sc.add("block", c, size=s, inside=CELLS[SIDES[k % 4]]) for k, (c, s) in enumerate(pairs[:n_named])]
    for c, s in pairs[n_named:]:
        sc.add("block", c, size=s, inside=CELLS["center"])
    return idx, {i: list(CORNERS) for i in idx}, ()


def _bowls(match):
    def build(rng, f, sc):
        n = rng.integers(2, 6)
        colors = list(rng.choice(list(COLORS), n, replace=False))
        bowls = {c: sc.add("bowl", c) for c in colors}
        rects = [_bowl_rect(sc.objs[b]) for b in bowls.values()]
        idx = sc.blocks([(c, ("small", "big")[rng.integers(2)]) for c in colors], outside=rects)
        targets = {i: [f"{c} bowl"] if match else [f"{b} bowl" for b in colors if b != c] for i, c in zip(idx, colors)}
        return idx, targets, ()
    return build


def _colors_to_zones(rng, f, sc):
    k = rng.integers(2, 4)
    colors = list(rng.choice(list(COLORS), k, replace=False))
    zones = [sc.add("zone", c) for c in colors]
    rects = [_zone_rect(sc.objs[z]) for z in zones]
    pairs = [(c, s) for c in colors for s in SIZES if rng.random() < 0.75 or s == "small"]
    idx = sc.blocks(pairs, outside=rects)
    return idx, {i: [f"{c} zone"] for i, (c, _) in zip(idx, pairs)}, ()


def _symmetry(axis, target_field):
    def build(rng, f, sc):
        target = f.get(target_field, "blank space") if axis != "vertical" else "bottom area"
        sym = sorted(SYMMETRIC[axis])
        asym = sorted(set(LETTERS) - SYMMETRIC[axis])
        n_sym, n_asym = rng.integers(2, 6 if axis == "vertical" else 5), rng.integers(1, 4)  # a corner holds 4
        letters = list(rng.choice(sym, n_sym, replace=False)) + list(rng.choice(asym, n_asym, replace=False))
        region = REGIONS[target]
        sc.keepout.append(region)  # keep the target region clear so it has room for every letter
        idx = [sc.add("letter", c, letter=ch) for ch, c in _unique_tiles(rng, letters)]
        return idx[:n_sym], {i: [target] for i in idx[:n_sym]}, ()
    return build


def _spell_sampler(pick_word):
    def sample(rng, f):
        word, extra = pick_word(rng)
        sc = _Scene(rng, keepout=list(SLOTS.values()))
        idx = [sc.add("letter", c, letter=ch) for ch, c in _unique_tiles(rng, list(word) + extra)]
        named = [i for i in idx if sc.objs[i].letter in word]
        return sc.objs, Goal("spell", named=named, word=word, park_avoid=tuple(SLOTS))
    return sample


def _ordered(reverse=False, consonants=False):
    def pick(rng):
        if consonants:
            cons = sorted(rng.choice(sorted(set(LETTERS) - VOWELS), rng.integers(2, 7), replace=False))
            vow = list(rng.choice(sorted(VOWELS), rng.integers(1, 3), replace=False))
            return "".join(cons), vow
        letters = sorted(rng.choice(list(LETTERS), rng.integers(2, 7), replace=False), reverse=reverse)
        return "".join(letters), []
    return pick


def _word_from(words, longest):
    """A word plus distractor letters such that it is the unique (longest) formable word of the list."""
    def pick(rng):
        while True:
            word = words[rng.integers(len(words))]
            pool = [ch for ch in LETTERS if ch not in word]
            extra = list(rng.choice(pool, rng.integers(1, 4), replace=False))
            ok = [w for w in words if formable(w, word + "".join(extra))]
            if longest:
                ok = [w for w in ok if len(w) >= len(word)]
            if ok == [word]:
                return word, extra
    return pick


def _zone_rect(o):
    return (o.x - ZONE / 2, o.y - ZONE / 2, o.x + ZONE / 2, o.y + ZONE / 2)


def _bowl_rect(o):
    return (o.x - BOWL_R, o.y - BOWL_R, o.x + BOWL_R, o.y + BOWL_R)


_AREA_PAIRS = ("top area", "bottom area", "left area", "right area")
TASKS = {t.name: t for t in [
    Task("stack-all", "stacking", "stack all the blocks", _stack_sampler(_groups_all)),
    Task("stack-same-size", "stacking", "stack blocks of the same size", _stack_sampler(_groups_same_size)),
    Task("stack-alternate-colors", "stacking", "stack blocks in alternate colors",
         _stack_sampler(_groups_alternate, alternate=True)),
    Task("stack-primary-left", "stacking", "stack only the primary color blocks on the left side",
         _stack_sampler(_groups_primary, left=True)),
    Task("move-all-to-area", "sort", "move all the blocks to the {area}", _place_sampler(_all_to_area),
         {"area": _AREA_PAIRS}),
    Task("move-color-to-zone", "sort", "move all the {color} blocks to the {zcolor} zone",
         _place_sampler(_color_to_zone), {"color": tuple(COLORS), "zcolor": tuple(COLORS)}),
    Task("move-area-to-area", "sort", "move all the blocks in the {src} to the {dst}", _place_sampler(_area_to_area),
         {"src": _AREA_PAIRS, "dst": _AREA_PAIRS}),
    Task("move-sides-to-corners", "sort", "move all the blocks on the sides to the corners",
         _place_sampler(_sides_to_corners)),
    Task("match-bowls", "matching", "put the blocks in the bowls with matching colors", _place_sampler(_bowls(True))),
    Task("mismatch-bowls", "matching", "put the blocks in the bowls with mismatching colors",
         _place_sampler(_bowls(False))),
    Task("color-to-zone", "matching", "put the blocks of the same color in the zone with matching color",
         _place_sampler(_colors_to_zones)),
    Task("vertical-symmetry", "shape", "sort the vertically symmetrical letters to the bottom side",
         _place_sampler(_symmetry("vertical", ""))),
    Task("horizontal-symmetry", "shape", "sort the horizontally symmetrical letters to the blank space",
         _place_sampler(_symmetry("horizontal", "")), {"_keepout": [BLANK["blank space"]]}, ("blank",)),
    Task("central-symmetry", "shape", "sort the centrally symmetrical letters to the {corner}",
         _place_sampler(_symmetry("central", "corner")), {"corner": CORNERS}),
    Task("alphabetical", "orders", "put the letters on the table in alphabetical order",
         _spell_sampler(_ordered()), markings=("slots",)),
    Task("reverse-alphabetical", "orders", "put the letters on the table in reverse alphabetical order",
         _spell_sampler(_ordered(reverse=True)), markings=("slots",)),
    Task("consonants-in-order", "orders", "sort the consonants from all letters in order",
         _spell_sampler(_ordered(consonants=True)), markings=("slots",)),
    Task("longest-word", "spell", "spell words that are as long as possible",
         _spell_sampler(_word_from(WORDS["longest"], True)), markings=("slots",)),
    Task("cs-conference", "spell", "spell out the name of a top CS conference",
         _spell_sampler(_word_from(WORDS["conference"], False)), markings=("slots",)),
    Task("transportation", "spell", "spell out the name of a common transportation",
         _spell_sampler(_word_from(WORDS["transport"], False)), markings=("slots",)),
]}
FAMILIES = ("stacking", "sort", "matching", "shape", "orders", "spell")
VOCAB = _vocab()


def _sample_fields(task, rng):
    f = {k: v for k, v in task.fields.items() if k.startswith("_")}
    for k, vals in task.fields.items():
        if not k.startswith("_"):
            f[k] = vals[rng.integers(len(vals))]
    if task.name == "move-area-to-area":  # source and destination must be opposite areas
        f["dst"] = {"top area": "bottom area", "bottom area": "top area", "left area": "right area",
                    "right area": "left area"}[f["src"]]
    return f

# ----------------------------------------------------------------------------- the environment


class BlockWorldEnv(gym.Env):
    """One LoHoRavens-style long-horizon task on a 2D table.

    Observation: `{"image": Box(0, 255, (S, S, 3), uint8)}`, the top-down RGB frame (S = `image_size`).
    Action: `Box(0, 1, (4,), float32)` = (pick_x, pick_y, place_x, place_y) in table coordinates;
        values outside [0, 1] are clipped to the table, NaN/inf raise ValueError and change nothing.
        The pick takes the topmost block/letter whose footprint holds the point; an empty pick changes
        nothing and sets `info["error"]`.
    Reward: the change in task progress (in [0, 1]) caused by the step.
    Termination: `terminated` on success; `truncated` after `max_steps` = oracle moves at reset + 2.
    Info: `instruction`, `progress`, `success`, `steps`, `max_steps`, and `error` after a failed pick.
    """
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, task, image_size=64, seed=None, render_mode="rgb_array"):
        if task not in TASKS:
            raise KeyError(f"unknown task {task!r}; choose from {sorted(TASKS)}")
        if not isinstance(image_size, (int, np.integer)) or image_size < 32:
            raise ValueError(f"image_size must be an int >= 32, got {image_size!r}")
        self.task, self.image_size, self.render_mode = TASKS[task], int(image_size), render_mode
        self.observation_space = gym.spaces.Dict(
            {"image": gym.spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)})
        self.action_space = gym.spaces.Box(0.0, 1.0, (4,), np.float32)
        self._first_seed = seed
        self.objects, self.goal, self.instruction = [], None, ""

    # --- gymnasium API
    def reset(self, seed=None, options=None):
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        while True:
            f = _sample_fields(self.task, self.np_random)
            try:
                self.objects, self.goal = self.task.sampler(self.np_random, f)
                break
            except _Resample:
                continue
        self.instruction = self.task.template.format(**f)
        self._start = [(o.x, o.y, o.level, o.support, o.container) for o in self.objects]
        self.steps, self.max_steps = 0, self._moves_at_reset() + 2
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a = np.clip(a, 0.0, 1.0)
        before = self.progress()
        error = self.move(a[:2], a[2:])
        self.steps += 1
        info = self._info()
        if error:
            info["error"] = error
        success = info["success"]
        return self._obs(), info["progress"] - before, success, self.steps >= self.max_steps and not success, info

    def render(self):
        return render(self.objects, self.image_size, self.task.markings)

    def _obs(self):
        return {"image": self.render()}

    def _info(self):
        return {"instruction": self.instruction, "progress": self.progress(), "success": self.is_success(),
                "steps": self.steps, "max_steps": self.max_steps}

    # --- the pick-and-place primitive (Ravens suction PickPlace in 2D)
    def move(self, pick, place):
        """Pick the topmost object under `pick` and put it at `place`. Returns an error string or None."""
        i = self._topmost(*pick, kinds=("block", "letter"))
        if i is None:
            return f"failed pick: no block or letter at ({pick[0]:.3f}, {pick[1]:.3f})"
        o = self.objects[i]
        riders = self._above(i)   # suction on the exposed rim of a covered block lifts what sits on it too
        half = o.side / 2
        px, py = float(np.clip(place[0], half, 1 - half)), float(np.clip(place[1], half, 1 - half))
        below = self._topmost(px, py, kinds=("block",), exclude={i, *riders}) if o.kind == "block" else None
        bowl = next((j for j, b in enumerate(self.objects) if b.kind == "bowl"
                     and (b.x - px) ** 2 + (b.y - py) ** 2 < BOWL_R ** 2), None)
        if below is not None:  # stacked: self-aligns on the top of the stack there (one block on a block)
            chain = [below] + self._above(below)
            below = chain[chain.index(i) - 1] if i in chain else chain[-1]
            s = self.objects[below]
            o.x, o.y, o.level, o.support, o.container = s.x, s.y, s.level + 1, below, None
        elif bowl is not None:
            b = self.objects[bowl]
            o.x, o.y, o.level, o.support, o.container = b.x, b.y, 0, None, bowl
        else:
            o.x, o.y, o.level, o.support, o.container = px, py, 0, None, None
        for n, k in enumerate(riders, 1):
            r = self.objects[k]
            r.x, r.y, r.level, r.container = o.x, o.y, o.level + n, None
        if below is None and bowl is None:
            self._settle(i)
        return None

    def _above(self, j):
        """The objects stacked on j, bottom-up."""
        above = {o.support: k for k, o in enumerate(self.objects) if o.support is not None}
        out = []
        while j in above:
            j = above[j]
            out.append(j)
        return out

    def _topmost(self, x, y, kinds, exclude=()):
        hits = [(o.level, j) for j, o in enumerate(self.objects) if o.kind in kinds and j not in exclude
                and abs(o.x - x) <= o.side / 2 and abs(o.y - y) <= o.side / 2]
        return max(hits)[1] if hits else None

    def _settle(self, placed):
        """pymunk resolves overlaps among the objects on the table; stacks ride on their base."""
        table = [j for j, o in enumerate(self.objects) if o.movable and o.level == 0 and o.container is None]
        if not _overlaps([self.objects[j] for j in table]):
            return
        p = self.objects[placed]
        if any(abs(self.objects[j].x - p.x) < 1e-6 and abs(self.objects[j].y - p.y) < 1e-6 for j in table if j != placed):
            p.x += 0.002 * np.sign(0.5 - p.x) or 0.002   # dead on top of another: give the contact a direction
            p.y += 0.002 * np.sign(0.5 - p.y) or 0.002
        space = pymunk.Space()
        space.collision_slop, space.collision_bias = 0.01, 1e-4
        lo, hi = -0.5, 100.5   # walls whose inner faces are the table edges
        for a, b in [((lo, lo), (hi, lo)), ((hi, lo), (hi, hi)), ((hi, hi), (lo, hi)), ((lo, hi), (lo, lo))]:
            space.add(pymunk.Segment(space.static_body, a, b, 0.5))
        bodies = {}
        for j in table:
            o = self.objects[j]
            body = pymunk.Body(100.0 if j == placed else 1.0, float("inf"))
            body.position = (o.x * 100, o.y * 100)
            space.add(body, pymunk.Poly.create_box(body, (o.side * 100, o.side * 100)))
            bodies[j] = body
        for step in range(240):
            if step == 60 and placed in bodies:   # still jammed (e.g. against a wall): let the placed object yield too
                bodies[placed].mass = 1.0
            space.step(1 / 60)
            for body in bodies.values():  # quasi-static pushing: no momentum carried between steps
                body.velocity = (0, 0)
            for j, body in bodies.items():   # a hard table edge: nothing may sink into a wall
                o, h = self.objects[j], self.objects[j].side / 2
                o.x, o.y = min(max(body.position.x / 100, h), 1 - h), min(max(body.position.y / 100, h), 1 - h)
                body.position = (o.x * 100, o.y * 100)
            if not _overlaps([self.objects[j] for j in table]):
                break
        for o in sorted(self.objects, key=lambda o: o.level):
            if o.support is not None:
                o.x, o.y = self.objects[o.support].x, self.objects[o.support].y

    # --- task state
    def state(self):
        """List of dicts: kind, color, size, letter, x, y, level, container (bowl name), on (block below)."""
        return [{"kind": o.kind, "color": o.color, "size": o.size, "letter": o.letter, "x": o.x, "y": o.y,
                 "level": o.level, "container": None if self._bowl_of(j) is None else self.objects[self._bowl_of(j)].name,
                 "on": None if o.support is None else self.objects[o.support].name}
                for j, o in enumerate(self.objects)]

    def describe(self):
        """A scene caption listing every object and where it is (text for the semantic encoder)."""
        parts = []
        for j, o in enumerate(self.objects):
            if o.support is not None:
                where = f"on the {self.objects[o.support].name}"
            elif o.container is not None:
                where = f"in the {self.objects[o.container].name}"
            else:
                where = f"{preposition(_cell_of(o.x, o.y))} the {_cell_of(o.x, o.y)}"
            parts.append(f"{o.name} {where}")
        return " and ".join(parts)

    def visible_objects(self):
        """Names and drawn centres (table coordinates) of the movable objects nothing rests on, padded to
        MAX_OBJECTS with "" / 0: the pairs a region-level image-text loss reads (not in the paper)."""
        shift = max(1, self.image_size // 32) / self.image_size   # render() draws level l offset up-left by l shifts
        top = [o for j, o in enumerate(self.objects) if o.movable and not self._above(j)]
        names = [o.name for o in top] + [""] * (MAX_OBJECTS - len(top))
        xy = [(o.x - o.level * shift, o.y - o.level * shift) for o in top] + [(0.0, 0.0)] * (MAX_OBJECTS - len(top))
        return names, np.array(xy, np.float32)

    def _bowl_of(self, j):
        while self.objects[j].support is not None:
            j = self.objects[j].support
        return self.objects[j].container

    def _stayed(self):
        """Objects the instruction does not name must stay put."""
        named = set(self.goal.named)
        for j, (o, (x, y, lvl, sup, cont)) in enumerate(zip(self.objects, self._start)):
            if o.movable and j not in named and (abs(o.x - x) > STAY_TOL or abs(o.y - y) > STAY_TOL or
                                                 o.level != lvl or o.support != sup or o.container != cont):
                return False
        return True

    def _in_target(self, j, target):
        o = self.objects[j]
        if target.endswith("bowl"):
            b = self._bowl_of(j)
            return b is not None and self.objects[b].name == target
        if target.endswith("zone"):
            z = next(z for z in self.objects if z.kind == "zone" and z.name == target)
            return _inside(o.x, o.y, _zone_rect(z))
        return _inside(o.x, o.y, REGIONS[target])

    def _towers(self):
        """Every stack of blocks as a bottom-up list of indices."""
        above = {o.support: j for j, o in enumerate(self.objects) if o.support is not None}
        towers = []
        for j, o in enumerate(self.objects):
            if o.kind == "block" and o.support is None:
                t = [j]
                while t[-1] in above:
                    t.append(above[t[-1]])
                towers.append(t)
        return towers

    def _prefix(self, tower, group):
        """Length of the bottom part of `tower` that is a valid start of the goal tower for `group`."""
        g = self.goal
        if g.left and not _inside(self.objects[tower[0]].x, self.objects[tower[0]].y, AREAS["left area"]):
            return 0
        k = 0
        while k < len(tower) and tower[k] in group and (
                not g.alternate or k == 0 or self.objects[tower[k]].color != self.objects[tower[k - 1]].color):
            k += 1
        return k

    def _first(self, idx):
        """The object among idx that comes first in the visible order (Obj.order)."""
        return min(idx, key=lambda j: self.objects[j].order)

    def _main_tower(self, group):
        """(prefix length, tower) of the tower that best starts the goal; ties: visible order of the base."""
        t = min(self._towers(), key=lambda t: (-self._prefix(t, group), self.objects[t[0]].order), default=[])
        return (self._prefix(t, group) if t else 0), t

    def _slot_of(self, j):
        o = self.objects[j]
        return next((k for k, r in enumerate(SLOTS.values()) if _inside(o.x, o.y, r)), None)

    def _slot_contents(self):
        slots = [[] for _ in SLOTS]
        for j, o in enumerate(self.objects):
            if o.kind == "letter" and self._slot_of(j) is not None:
                slots[self._slot_of(j)].append(j)
        return slots

    def _done_and_total(self):
        g = self.goal
        if g.kind == "stack":
            done = total = 0
            for group in g.towers:
                k, t = self._main_tower(group)
                done += max(k - 1, 0) + (g.left and k > 0) - (k == len(group) and len(t) > k)
                total += len(group) - 1 + g.left
            return done, total
        if g.kind == "place":
            return sum(any(self._in_target(j, t) for t in ts) for j, ts in g.targets.items()), len(g.targets)
        slots = self._slot_contents()
        done = sum(len(s) == 1 and self.objects[s[0]].letter == ch for s, ch in zip(slots, g.word))
        return done - sum(len(s) > 0 for s in slots[len(g.word):]), len(g.word)

    def progress(self):
        done, total = self._done_and_total()
        return float(np.clip(done / total, 0.0, 1.0)) * (1.0 if self._stayed() else 0.5)

    def is_success(self):
        done, total = self._done_and_total()
        return done == total and self._stayed() and (self.goal.kind != "spell" or self._spell_exact())

    def _spell_exact(self):
        slots = self._slot_contents()
        return all(len(s) == 0 for s in slots[len(self.goal.word):])

    def _moves_at_reset(self):
        done, total = self._done_and_total()
        return total - done

    # --- the oracle
    def oracle_step(self):
        """Next expert step `(action_text, pick_xy, place_xy)` from the current state; None when solved, or
        when no move can help (every goal is met but an object the instruction does not name was moved)."""
        if self.is_success():
            return None
        text = {"stack": self._oracle_stack, "place": self._oracle_place, "spell": self._oracle_spell}[self.goal.kind]()
        if text is None:
            return None
        pick, place = self.ground(text)
        return text, pick, place

    def _free_top(self, j):
        """The object to move first to free j: the top of j's stack (j itself if nothing is on it)."""
        return ([j] + self._above(j))[-1]

    def _park(self, j):
        avoid = set(self.goal.park_avoid)
        for region in PARK_ORDER:
            if region not in avoid and not any(_overlap_rect(REGIONS[region], REGIONS[a]) for a in avoid
                                               if a in REGIONS):
                if self._free_spot(j, REGIONS[region]) is not None:
                    return action_text(self.objects[j].name, region)
        raise RuntimeError("no free spot to park an object")

    def _oracle_stack(self):
        g = self.goal
        for group in g.towers:
            k, main = self._main_tower(group)
            if k == len(group) and len(main) == k:
                continue
            if len(main) > k and k > 0:                      # something wrong sits on the tower: clear it
                return self._park(main[-1])
            if k == 0:                                       # no tower started yet
                j = self._free_top(self._first(group))
                if j not in group:
                    return self._park(j)
                return action_text(self.objects[j].name, "left area") if g.left else self._park(j)
            top = self.objects[main[-1]]
            rest = [j for j in group if j not in main]
            fits = [j for j in rest if not g.alternate or self.objects[j].color != top.color]
            if not fits:
                return self._park(main[-1])
            free = [j for j in fits if self._free_top(j) == j]
            if free:
                return action_text(self.objects[self._first(free)].name, top.name)
            return self._park(self._free_top(self._first(fits)))
        return None

    def _oracle_place(self):
        todo = [j for j, ts in self.goal.targets.items() if not any(self._in_target(j, t) for t in ts)]
        # objects sitting where another object belongs (a wrong bowl, zone or region) move first
        taken = {t for ts in self.goal.targets.values() for t in ts}
        todo.sort(key=lambda j: (not any(self._in_target(j, t) for t in taken), self.objects[j].order))
        for j in todo:
            if self._free_top(j) == j:
                return action_text(self.objects[j].name, self._choose_target(j))
        return self._park(self._free_top(todo[0])) if todo else None

    def _choose_target(self, j):
        """Among j's allowed targets, the nearest empty bowl, else the nearest region with a free spot."""
        ts = self.goal.targets[j]
        o = self.objects[j]
        def dist(t):
            if t.endswith("bowl"):
                b = self.objects[self._find(t)]
                return (o.x - b.x) ** 2 + (o.y - b.y) ** 2
            x0, y0, x1, y1 = self._rect(t)
            return (o.x - (x0 + x1) / 2) ** 2 + (o.y - (y0 + y1) / 2) ** 2
        if ts[0].endswith("bowl"):
            free = [t for t in ts if not any(self._bowl_of(k) == self._find(t) for k in range(len(self.objects))
                                             if self.objects[k].movable)]
        else:
            free = [t for t in ts if self._free_spot(j, self._rect(t)) is not None]
        return min(free or ts, key=dist)

    def _oracle_spell(self):
        word, slots = self.goal.word, self._slot_contents()
        for k, s in enumerate(slots):
            wrong = [j for j in s if k >= len(word) or self.objects[j].letter != word[k] or len(s) > 1]
            if wrong:
                return self._park(wrong[-1])
        for k, ch in enumerate(word):
            if not slots[k]:
                placed = {j for s in slots for j in s}
                j = self._first([j for j in self.goal.named if self.objects[j].letter == ch and j not in placed])
                return action_text(self.objects[j].name, f"slot {k + 1}")
        return None

    def valid_actions(self):
        """Action texts that raise progress from this state (plus the oracle's step if only a repair helps)."""
        acts = set()
        g = self.goal
        if g.kind == "place":
            for j, ts in g.targets.items():
                if self._free_top(j) == j and not any(self._in_target(j, t) for t in ts):
                    acts |= {action_text(self.objects[j].name, t) for t in ts}
        elif g.kind == "spell":
            slots = self._slot_contents()
            placed = {j for s in slots for j in s}
            for k, ch in enumerate(g.word):
                if not slots[k]:
                    acts |= {action_text(self.objects[j].name, f"slot {k + 1}") for j in g.named
                             if self.objects[j].letter == ch and j not in placed}
        else:   # onto any tower that is a clean, longest start of the goal tower
            for group in g.towers:
                k = self._main_tower(group)[0]
                for t in self._towers():
                    if k > 0 and self._prefix(t, group) == k == len(t):
                        top = self.objects[t[-1]]
                        acts |= {action_text(self.objects[j].name, top.name) for j in group if j not in t and
                                 self._free_top(j) == j and (not g.alternate or self.objects[j].color != top.color)}
        step = self.oracle_step()
        if step is not None:
            acts.add(step[0])
        return sorted(acts)

    # --- language grounding
    def _find(self, name):
        return next((j for j, o in enumerate(self.objects) if o.name == name), None)

    def _rect(self, target):
        if target.endswith("zone"):
            return _zone_rect(self.objects[self._find(target)])
        return REGIONS[target]

    def ground(self, text):
        """Action text -> `(pick_xy, place_xy)`; `done` -> None; raises GroundingError with the reason."""
        if not isinstance(text, str):
            raise GroundingError(f"action must be a string, got {type(text).__name__}")
        text = " ".join(text.split())
        if text == "done":
            return None
        m = ACTION_RE.match(text)
        if m is None:
            raise GroundingError(f"does not parse as 'pick the <object> and place it <on|in|at> the <target>': {text!r}")
        j = self._find(m["obj"])
        if j is None:
            raise GroundingError(f"no {m['obj']} on the table")
        if self._free_top(j) != j:
            raise GroundingError(f"the {m['obj']} is under the {self.objects[self._free_top(j)].name}")
        o, tgt = self.objects[j], m["tgt"]
        if tgt == o.name:
            raise GroundingError(f"cannot place the {tgt} on itself")
        if tgt in REGIONS or tgt.endswith("zone"):
            if tgt.endswith("zone") and self._find(tgt) is None:
                raise GroundingError(f"no {tgt} on the table")
            rect = self._rect(tgt)
            if tgt in SLOTS:
                return (o.x, o.y), ((rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2)
            return (o.x, o.y), self._free_spot(j, rect) or self._free_spot(j, rect, strict=False)
        k = self._find(tgt)
        if k is None:
            raise GroundingError(f"no {tgt} on the table")
        if self.objects[k].kind not in ("block", "bowl"):
            raise GroundingError(f"cannot place on the {tgt}")
        return (o.x, o.y), (self.objects[k].x, self.objects[k].y)

    def _free_spot(self, j, rect, strict=True, step=0.02):
        """The first point of `rect` in reading order (so regions pack tightly) where object j fits without
        touching anything; None if there is none, or with strict=False the point of least overlap."""
        half, inset = self.objects[j].side / 2, 0.01  # membership is by center, so footprints may stick out
        x0, y0, x1, y1 = rect
        xs = np.arange(max(x0 + inset, half), min(x1 - inset, 1 - half) + 1e-9, step)
        ys = np.arange(max(y0 + inset, half), min(y1 - inset, 1 - half) + 1e-9, step)
        if len(xs) == 0 or len(ys) == 0:
            return None
        gx, gy = (g.ravel() for g in np.meshgrid(xs, ys))
        overlap = np.zeros(len(gx))
        obstacles = [(o.x, o.y, BOWL_R if o.kind == "bowl" else o.side / 2) for k, o in enumerate(self.objects)
                     if k != j and o.kind != "zone" and not (o.movable and o.level > 0)]
        if "slots" in self.task.markings:
            obstacles += [((r[0] + r[2]) / 2, (r[1] + r[3]) / 2, (r[2] - r[0]) / 2) for r in SLOTS.values()
                          if not _overlap_rect(rect, r)]
        for (ox, oy, oh) in obstacles:
            reach = half + oh + MARGIN
            overlap += np.clip(reach - np.abs(gx - ox), 0, None) * np.clip(reach - np.abs(gy - oy), 0, None)
        free = np.flatnonzero(overlap == 0)
        if len(free) == 0 and strict:
            return None
        i = free[0] if len(free) else int(np.argmin(overlap))
        return float(gx[i]), float(gy[i])


def _overlap_rect(a, b):
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _overlaps(objs, eps=2e-3):
    """Does any pair of squares overlap by more than eps? (a plain loop: a few objects, called in the physics loop)"""
    p = [(o.x, o.y, o.side) for o in objs]
    return any(abs(a[0] - b[0]) < (a[2] + b[2]) / 2 - eps and abs(a[1] - b[1]) < (a[2] + b[2]) / 2 - eps
               for i, a in enumerate(p) for b in p[i + 1:])


def _cell_of(x, y):
    return next(name for name, r in CELLS.items() if _inside(min(x, 1 - 1e-9), min(y, 1 - 1e-9), r))

# ----------------------------------------------------------------------------- rendering


def _px(v, S):
    return int(round(v * S))


def render(objects, S, markings=()):
    """Crisp top-down frame: markings, bowls and zones, then objects by level (each level offset up-left
    by one pixel over a dark shadow, so stacks are visible)."""
    img = np.empty((S, S, 3), np.uint8)
    img[:] = BACKGROUND
    rects = [SLOTS[s] for s in SLOTS] if "slots" in markings else []
    rects += [BLANK["blank space"]] if "blank" in markings else []
    for (x0, y0, x1, y1) in rects:
        cv2.rectangle(img, (_px(x0, S), _px(y0, S)), (_px(x1, S) - 1, _px(y1, S) - 1), MARKING, 1, cv2.LINE_8)
    for o in objects:
        if o.kind == "zone":
            h = _px(ZONE, S) // 2
            cx, cy = _px(o.x, S), _px(o.y, S)
            cv2.rectangle(img, (cx - h, cy - h), (cx + h, cy + h), COLORS[o.color], 1, cv2.LINE_8)
        elif o.kind == "bowl":
            cv2.circle(img, (_px(o.x, S), _px(o.y, S)), _px(BOWL_R, S), COLORS[o.color], max(1, S // 48), cv2.LINE_8)
    shift = max(1, S // 32)
    for o in sorted((o for o in objects if o.movable), key=lambda o: o.level):
        n = _px(o.side, S)
        x0 = _px(o.x, S) - n // 2 - o.level * shift
        y0 = _px(o.y, S) - n // 2 - o.level * shift
        _fill(img, x0 + shift, y0 + shift, n, (0, 0, 0))
        _fill(img, x0, y0, n, COLORS[o.color])
        if o.kind == "letter":
            g = FONT[o.letter]
            scale = max(1, n // 9)
            g = np.kron(g, np.ones((scale, scale), bool))
            gy, gx = y0 + (n - g.shape[0]) // 2, x0 + (n - g.shape[1]) // 2
            sub = img[max(gy, 0):gy + g.shape[0], max(gx, 0):gx + g.shape[1]]
            sub[g[max(-gy, 0):max(-gy, 0) + sub.shape[0], max(-gx, 0):max(-gx, 0) + sub.shape[1]]] = INK
        elif o.level > 0:  # a dark rim tells a stacked block from the one below
            _rim(img, x0, y0, n)
    return img


def _fill(img, x0, y0, n, color):
    S = img.shape[0]
    img[max(y0, 0):min(y0 + n, S), max(x0, 0):min(x0 + n, S)] = color


def _rim(img, x0, y0, n):
    S = img.shape[0]
    xa, xb, ya, yb = max(x0, 0), min(x0 + n, S), max(y0, 0), min(y0 + n, S)
    if xb - xa < 3 or yb - ya < 3:
        return
    sub = img[ya:yb, xa:xb]
    sub[[0, -1], :] = (sub[[0, -1], :] * 0.55).astype(np.uint8)
    sub[1:-1, [0, -1]] = (sub[1:-1, [0, -1]] * 0.55).astype(np.uint8)

# ----------------------------------------------------------------------------- public helpers


def make(task, seed=None, image_size=64):
    """A Gymnasium env for one task; `seed` seeds the first `reset()` that passes no seed."""
    return BlockWorldEnv(task, image_size=image_size, seed=seed)


def random_move(env, rng):
    """A random pick-and-place of one of the task's named objects to a random point (for recovery tests)."""
    u = env.unwrapped
    free = [j for j in u.goal.named if u._free_top(j) == j]
    free = free or [j for j, o in enumerate(u.objects) if o.movable and u._free_top(j) == j]   # all named ones covered
    j = free[rng.integers(len(free))]
    return np.array([u.objects[j].x, u.objects[j].y, *rng.uniform(0.05, 0.95, 2)], np.float32)


def collect(tasks, episodes, seed=0, image_size=64, progress=False):
    """Oracle demonstrations: `episodes` per task, episode e of a task seeded `seed + 2 e` (train seeds
    are even from 0, test seeds odd from 10001). Returns a dict of numpy arrays, one row per transition:
    task, instruction, x_t, action, x_next, pick, place, episode, step, caption (describe() of x_t),
    obj_name, obj_xy (visible_objects() of x_t)."""
    rows = {k: [] for k in ("task", "instruction", "x_t", "action", "x_next", "pick", "place", "episode", "step",
                            "caption", "obj_name", "obj_xy")}
    tasks = [tasks] if isinstance(tasks, str) else list(tasks)
    it = [(t, e) for t in tasks for e in range(episodes)]
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="collect", unit="ep")
    for n, (task, e) in enumerate(it):
        env = BlockWorldEnv(task, image_size=image_size)
        obs, info = env.reset(seed=seed + 2 * e)
        for t in range(env.max_steps):
            step = env.oracle_step()
            if step is None:
                break
            text, pick, place = step
            scene = (env.describe(), *env.visible_objects())
            nxt, _, term, trunc, _ = env.step(np.array([*pick, *place], np.float32))
            for k, v in zip(rows, (task, info["instruction"], obs["image"], text, nxt["image"], pick, place, n, t,
                                   *scene)):
                rows[k].append(v)
            obs = nxt
            if term or trunc:
                break
    out = {k: np.array(v) for k, v in rows.items()}
    if len(rows["x_t"]) == 0:
        out["x_t"] = out["x_next"] = np.zeros((0, image_size, image_size, 3), np.uint8)
        out["obj_name"], out["obj_xy"] = np.zeros((0, MAX_OBJECTS), "<U1"), np.zeros((0, MAX_OBJECTS, 2), np.float32)
    out["pick"], out["place"] = out["pick"].astype(np.float32), out["place"].astype(np.float32)
    return out


def save_npz(path, data):
    """Write arrays to .npz with fixed zip timestamps, so the same demos give byte-identical files."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for k in sorted(data):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(data[k]), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(k + ".npy", date_time=(1980, 1, 1, 0, 0, 0)), buf.getvalue(),
                        compress_type=zipfile.ZIP_DEFLATED)


def load_npz(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def split_by_episode(data, every=10):
    """90/10 split by episode (paper App. D): every 10th episode of every task is held out, so no episode
    is shared between the parts and every task appears in both."""
    ep = data["episode"]
    ids = np.unique(ep)
    held = ids[every - 1::every] if len(ids) >= every else ids[-1:]
    va = np.isin(ep, held)
    return {k: v[~va] for k, v in data.items()}, {k: v[va] for k, v in data.items()}


# ----------------------------------------------------------------------------- command line


def check(seeds=200, recovery_moves=2):
    """Oracle success per task from reset and after random non-oracle moves; returns rows for a table."""
    rows = []
    for name, task in TASKS.items():
        env = BlockWorldEnv(name)
        t0, res = time.perf_counter(), {"reset": [], "recovery": []}
        moves = []
        for s in range(seeds):
            for mode in res:
                env.reset(seed=10001 + 2 * s)
                rng = np.random.default_rng(s)
                if mode == "recovery":
                    for _ in range(rng.integers(1, recovery_moves + 1)):
                        a = random_move(env, rng)
                        env.move(a[:2], a[2:])
                    if not env._stayed():   # a random move pushed a distractor: the task cannot be solved
                        continue
                    budget = env._moves_at_reset() + 2 + 2 * recovery_moves + 2
                else:
                    budget = env.max_steps
                n = 0
                while not env.is_success() and n < budget:
                    _, pick, place = env.oracle_step()
                    env.move(pick, place)
                    n += 1
                res[mode].append(env.is_success())
                if mode == "reset":
                    moves.append(n)
        dt = time.perf_counter() - t0
        rows.append((name, task.family, np.mean(res["reset"]), np.mean(res["recovery"]), len(res["recovery"]),
                     np.mean(moves), min(moves), max(moves), (len(res["reset"]) + len(res["recovery"])) / dt))
    return rows


def bench(seconds=2.0):
    """Pick-place steps per second with rendering (random oracle-free actions) and demo collection rate."""
    env = BlockWorldEnv("move-all-to-area")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a = random_move(env, rng)
        _, _, term, trunc, _ = env.step(a)
        n += 1
        if term or trunc:
            env.reset()
    steps = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    data = collect(list(TASKS), 10, seed=0)
    eps = 10 * len(TASKS) / (time.perf_counter() - t0)
    return {"env_steps_per_s": steps, "collect_episodes_per_s": eps, "transitions": int(len(data["step"]))}


def contact_sheet(path="results/world.png", seed=10001, image_size=64):
    """Start frame and oracle-solved final frame of every task, with its instruction."""
    from matplotlib.figure import Figure   # no pyplot: leaves a notebook's backend alone
    fig = Figure(figsize=(20, 9.6))
    axes = fig.subplots(4, 10)
    for k, name in enumerate(TASKS):
        env = BlockWorldEnv(name, image_size=image_size)
        obs, info = env.reset(seed=seed)
        first = obs["image"]
        while (s := env.oracle_step()) is not None and env.steps < env.max_steps:
            obs, *_ = env.step(np.array([*s[1], *s[2]], np.float32))
        r, c = 2 * (k // 10), k % 10
        for row, im, label in ((r, first, name), (r + 1, obs["image"], f"solved in {env.steps}")):
            axes[row, c].imshow(im, interpolation="nearest")
            axes[row, c].set_title(label, fontsize=8)
            axes[row, c].axis("off")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=80)
    return path


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="The EVLP-mini block-and-letter world")
    ap.add_argument("--check", action="store_true", help="oracle success table over test seeds")
    ap.add_argument("--seeds", type=int, default=200, help="test seeds per task for --check")
    ap.add_argument("--bench", action="store_true", help="env steps/s and collection episodes/s")
    ap.add_argument("--sheet", action="store_true", help="write results/world.png")
    args = ap.parse_args()
    if args.check:   # printed and written to results/world_check.txt
        lines = [f"python envs.py --check --seeds {args.seeds}",
                 f"{'task':24s} {'family':9s} {'reset':>6s} {'recov':>6s} {'n_rec':>5s} {'moves':>5s} {'min':>3s} {'max':>3s} {'ep/s':>6s}"]
        for r in check(args.seeds):
            lines.append(f"{r[0]:24s} {r[1]:9s} {r[2]:6.3f} {r[3]:6.3f} {r[4]:5d} {r[5]:5.2f} {r[6]:3d} {r[7]:3d} {r[8]:6.1f}")
        print("\n".join(lines))
        if args.seeds == 200:
            os.makedirs("results", exist_ok=True)
            open("results/world_check.txt", "w").write("\n".join(lines) + "\n")
    if args.bench:
        print(bench())
    if args.sheet or not (args.check or args.bench):
        print("wrote", contact_sheet())
