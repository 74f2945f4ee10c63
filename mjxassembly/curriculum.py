"""CGRLS: the curriculum-guided reinforcement learning structure of thesis Sec. 3.6.

A curriculum is a **tree** -- top tasks (one per hardware) -> parameters -> sub-curricula,
each sub-curriculum a discrete value list or a continuous uniform range, ordered easy to hard
-- and a list of **stages**, each combining one sub-curriculum per parameter of every active
top task (thesis Fig. 22). Task 1 (Tables 3-4, 3-5) and Task 2 (Tables 3-6, 3-7) ship as JSON
under ``mjxassembly/data``: ``load("task1")``, ``load("task2")``.

Host side (numpy, plain dataclasses): :func:`load`, :func:`validate` (the rules of Sec. 3.6.1),
:func:`difficulty`, :func:`insert_intermediate` (the stall rule). Device side (pure JAX, jit
safe): :func:`compile_tables` turns a curriculum into :class:`CurriculumTables` -- one
installation-env curriculum vector per (stage, top task), with spare stage slots so that an
inserted stage changes no shape and nothing recompiles -- and :class:`CurriculumState` carries
the current stage, the success window and every env's assignment. :func:`sample` /
:func:`assign` give each env its vector (stage replay and the new-task proportion included),
:func:`record` counts finished episodes and advances the stage with ``jnp.where``.
:class:`CurriculumHook` plugs all of it into :mod:`mjxassembly.sac.train` (its ``EpisodeHook``
protocol) and hands each env its next vector with ``InstallationEnv.set_curriculum``.

**Compiled form.** :class:`~mjxassembly.envs.installation.InstallationEnv` draws every initial
condition itself, from a per-env vector of *distributions*
(:mod:`mjxassembly.envs.installation_task`: ``(low, high, step)`` triples, screw weights and a
target mode), with rejection sampling against unreachable or colliding starts. So a stage
compiles, per top task, into one such vector (hardware weight one-hot), and an env's "sample"
is the choice of (stage, top task) plus that vector; the env then draws the values. Every
sub-curriculum must therefore be expressible as such a distribution: lists must be arithmetic
grids (every list of the thesis is), vector-valued lists products of per-field grids, screw
lists one of the three target modes; :func:`load` rejects anything else.

**Readings of the garbled tables** (details and alternatives in each file's ``notes`` and in
the ``printed`` / ``note`` fields of the sub-curricula and stages):

* Values are written as printed: m, degrees (converted to rad on load), 1-based screw numbers
  (converted to 0-based). ``[a, b,, c]`` is the list ``a, b, ..., c`` with step ``b - a``
  (stored as ``grid [a, c, step]``); ``range(a, b)`` a continuous uniform range.
* Axes: the tables' X, Y, Z (Webots, attached to the hardware) are the env's
  (:data:`~mjxassembly.envs.installation_task.DIST_FIELDS`), so each column sets one field:
  ramp C1 X -> ``tool_x``, C2 -> ``tool_y``, C3 -> ``tool_z``, C4 Rz -> ``tool_rz``, C5 Ry ->
  ``tool_ry``, C6 -> ``hardware_z``; hinge track / operator C_i1 Y -> ``tool_y``, C_i2 X ->
  ``tool_x``, C_i3 -> ``tool_z``, C_i4 Rx -> ``tool_rx``, C_i5 Rz -> ``tool_rz``, C27 ->
  ``ur2_screw_z``, C28 -> ``hardware_z``; UR5e-2 offsets [X, Y, Z] -> ``ur2_x/y/z``.
* ``4-11`` stands for ``32`` wherever it appears (``C_{4-11}`` = C32, ``C_{4-111}`` = C321,
  ``C_{14-11}`` = C132, ``C_{24-11}`` = C232, ``C_{34-11}`` = C332); ``C_{132}`` in Task 1's C3
  column is C32; ``C_{4l}``, ``C_{7l}``, ``C_{I3I}`` are C41, C71, C131.
* Duplicate labels are renumbered down their column (Task 1 C4: C41..C45, C5: C51..C54; Task 2
  C34: C341..C345, C35: C351..C354, C27's ``C_{282}`` row = C274, C29's two ``C_{293}`` rows =
  C292, C293) and the stage tables are read with that numbering. Consequently Task 1 ends at
  C44 = [-60..60] deg / C53 = [0..50] deg, as Task 2 (numbered correctly) ends at C144 / C153:
  the last rotation sub-curricula are never selected (acknowledged rule violations).
* C62 / C362 ``[-0.2, -0.1,, 0.02]``: the end is off the 0.1 grid; read as -0.2..0.2 step 0.1,
  the bounds of the following ``range(-0.2, 0.2)``.
* UR5e-2 offsets ``range(-0.1, -0.1)`` are read literally (X fixed at -0.1, the X of every fixed
  offset in the tables); "move from offset" sets ``ur2_moves`` (Task 1 C72 included).
* Screw points: C161-C164 and C26x list the screw UR5e-2 starts at, which is also its target;
  C165 draws initial and target within one triple {1,2,3} / {4,5,6}, C166 over all six.
* The operator block's "from hinge track" (C21-C23) and "Hinge track initial Z position" (C28)
  are read as the operator's.
* Table 3-7: stage 4's C291 (between C292 and C293) is read as C292; stage 11's C152 / C252
  (after C153 / C253) as C153 / C253.
* **Deliberate deviation (issue 5):** the thesis dropped the ramp after Task 2's stage 7. Here
  stages 1-7 are the thesis' (the ramp enters at stage 6), and stages 8-11 keep the thesis'
  hinge-track / operator sub-curricula while the ramp continues with its own harder
  sub-curricula (designed here, following Task 1's order) up to Task 1's final stage.

**Rules checked on the shipped data** (:func:`validate`). Table 3-5 completes C7 (two
sub-curricula) at stage 5, before C5 is first advanced at stage 6, and never selects C45 /
C54; Table 3-7 never selects C145, C154, C245, C254 (nor, by the design above, C345, C354).
These are listed under ``acknowledged_violations`` in the data files: :func:`load` raises on
any violation that is not acknowledged, and on an acknowledgement that no longer applies.

**Stall rule** (Sec. 3.6.1): a stage without a first success within ``stall_episodes`` (5,000)
episodes gets an intermediate stage inserted before it (:func:`insert_intermediate`), on the
host between compiled chunks; the tables keep their shape (spare stage slots).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjxassembly.envs import installation_task as _task

__all__ = [
    "FIELDS",
    "Curriculum",
    "CurriculumCarry",
    "CurriculumConfig",
    "CurriculumError",
    "CurriculumHook",
    "CurriculumState",
    "CurriculumTables",
    "Parameter",
    "Stage",
    "SubCurriculum",
    "TopTask",
    "Violation",
    "assign",
    "choose",
    "compile_tables",
    "difficulty",
    "from_dict",
    "init_state",
    "insert_intermediate",
    "load",
    "metrics",
    "plot_stage_markers",
    "record",
    "sample",
    "shift_for_insertion",
    "stage_change_markers",
    "stage_matrix",
    "stalled",
    "success_by_task",
    "validate",
]

_log = logging.getLogger(__name__)

BUILTIN = ("task1", "task2")
"""Names of the curricula shipped in ``mjxassembly/data``."""

FIELDS = tuple(_task.DIST_FIELDS) + ("initial_screw", "target_screw", "ur2_moves")
"""Env fields a parameter may set: the installation env's distribution fields (m, rad),
the initial / target screw index (0-based) and the UR5e-2 move flag."""

_ANGLE_FIELDS = frozenset({"tool_rx", "tool_ry", "tool_rz"})
_SCREW_FIELDS = ("initial_screw", "target_screw")
_UNITS = {
    # unit: (allowed for, scale, offset, SI unit written back by Curriculum.to_dict)
    "m": ("length", 1.0, 0.0, "m"),
    "rad": ("angle", 1.0, 0.0, "rad"),
    "deg": ("angle", math.pi / 180.0, 0.0, "rad"),
    "index0": ("screw", 1.0, 0.0, "index0"),
    "index1": ("screw", 1.0, -1.0, "index0"),
    "flag": ("flag", 1.0, 0.0, "flag"),
}
_DECIMALS = 9  # values are rounded to this many decimals so that grids compare exactly


class CurriculumError(ValueError):
    """An invalid curriculum tree or stage list."""


def _field_kind(field: str) -> str:
    if field in _SCREW_FIELDS:
        return "screw"
    if field == "ur2_moves":
        return "flag"
    return "angle" if field in _ANGLE_FIELDS else "length"


def _categorical(field: str) -> bool:
    return _field_kind(field) in ("screw", "flag")


# ---------------------------------------------------------------------------------------------
# The tree
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SubCurriculum:
    """One difficulty level of a parameter (thesis ``C_ijk``), values in SI units.

    Attributes:
        label: unique name, e.g. ``"C13"``.
        kind: ``"list"`` (uniform over ``values``) or ``"range"`` (uniform in ``[lo, hi]`` per
            field, independently).
        values: list values, one tuple with a float per field of the parameter (``list``).
        lo, hi: bounds per field (``range``; ``lo == hi`` fixes a field).
        printed: the cell as the extracted thesis prints it, where that differs.
        note: the reading chosen for it.
    """

    label: str
    kind: str
    values: tuple[tuple[float, ...], ...] = ()
    lo: tuple[float, ...] = ()
    hi: tuple[float, ...] = ()
    printed: str | None = None
    note: str | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-field ``(min, max)`` over the list, or the range's ``(lo, hi)``."""
        if self.kind == "range":
            return np.asarray(self.lo), np.asarray(self.hi)
        v = np.asarray(self.values)
        return v.min(axis=0), v.max(axis=0)

    def same_content(self, other: "SubCurriculum") -> bool:
        if self.kind != other.kind:
            return False
        if self.kind == "range":
            return self.lo == other.lo and self.hi == other.hi
        return set(self.values) == set(other.values)


@dataclasses.dataclass(frozen=True)
class Parameter:
    """An influential parameter of a top task (thesis ``C_ij``).

    Attributes:
        key: e.g. ``"C16"``.
        name: what it is ("UR5e-2 initial screw point").
        fields: env fields it sets (:data:`FIELDS`), one value per field.
        units: SI unit of each field ("m", "rad", "index0", "flag").
        subs: sub-curricula, easiest first.
        note: reading notes.
    """

    key: str
    name: str
    fields: tuple[str, ...]
    units: tuple[str, ...]
    subs: tuple[SubCurriculum, ...]
    note: str | None = None

    def index(self, label: str) -> int:
        for k, sub in enumerate(self.subs):
            if sub.label == label:
                return k
        raise KeyError(label)


@dataclasses.dataclass(frozen=True)
class TopTask:
    """A top-layer task (thesis ``C_i``): one hardware and its parameters."""

    key: str
    name: str
    hardware: str
    parameters: tuple[Parameter, ...]


@dataclasses.dataclass(frozen=True)
class Stage:
    """A final curriculum stage: one sub-curriculum label per parameter of each active top task.

    ``name`` is a number ("3"; an inserted stage gets the midpoint of its neighbours, "2.5").
    """

    name: str
    subs: tuple[str, ...]
    printed: str | None = None
    note: str | None = None

    @property
    def number(self) -> float:
        return float(self.name)


@dataclasses.dataclass(frozen=True)
class Curriculum:
    """A curriculum tree with its ordered stages (see :func:`load`).

    Attributes:
        name: "task1", "task2", or the file's name.
        title: what it trains.
        top_tasks: in the thesis' order of difficulty.
        stages: the ordered stage list (thesis Tables 3-5, 3-7).
        notes: the readings chosen for the source tables.
        acknowledged_violations: ids of :func:`validate` violations the data keeps on purpose.
    """

    name: str
    title: str
    top_tasks: tuple[TopTask, ...]
    stages: tuple[Stage, ...]
    notes: tuple[str, ...] = ()
    acknowledged_violations: tuple[str, ...] = ()

    @property
    def parameters(self) -> tuple[tuple[int, Parameter], ...]:
        """All parameters, flattened in tree order, as ``(top task index, parameter)``."""
        return tuple((t, p) for t, task in enumerate(self.top_tasks) for p in task.parameters)

    @property
    def hardware(self) -> tuple[str, ...]:
        return tuple(task.hardware for task in self.top_tasks)

    def sub(self, label: str) -> tuple[int, int]:
        """``(flat parameter index, sub-curriculum index)`` of a label."""
        for q, (_, p) in enumerate(self.parameters):
            for k, s in enumerate(p.subs):
                if s.label == label:
                    return q, k
        raise KeyError(label)

    def stage_index(self, name: str) -> int:
        for i, st in enumerate(self.stages):
            if st.name == name:
                return i
        raise KeyError(name)

    def to_dict(self) -> dict:
        """JSON-ready form (SI units) that :func:`from_dict` reads back to an equal object."""

        def sub_dict(s: SubCurriculum, n_fields: int) -> dict:
            d: dict[str, Any] = {"label": s.label}
            if s.kind == "list":
                d["list"] = [v[0] for v in s.values] if n_fields == 1 else [list(v) for v in s.values]
            else:
                d["range"] = [s.lo[0], s.hi[0]] if n_fields == 1 else [list(s.lo), list(s.hi)]
            for k in ("printed", "note"):
                if getattr(s, k) is not None:
                    d[k] = getattr(s, k)
            return d

        def stage_dict(st: Stage) -> dict:
            d: dict[str, Any] = {"name": st.name, "subs": list(st.subs)}
            for k in ("printed", "note"):
                if getattr(st, k) is not None:
                    d[k] = getattr(st, k)
            return d

        return {
            "name": self.name,
            "title": self.title,
            "notes": list(self.notes),
            "acknowledged_violations": list(self.acknowledged_violations),
            "top_tasks": [
                {
                    "key": t.key, "name": t.name, "hardware": t.hardware,
                    "parameters": [
                        {"key": p.key, "name": p.name, "fields": list(p.fields), "units": list(p.units),
                         "subs": [sub_dict(s, len(p.fields)) for s in p.subs],
                         **({"note": p.note} if p.note is not None else {})}
                        for p in t.parameters
                    ],
                }
                for t in self.top_tasks
            ],
            "stages": [stage_dict(st) for st in self.stages],
        }


# ---------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------


def _round(x: float) -> float:
    return float(round(float(x), _DECIMALS)) + 0.0  # + 0.0 turns -0.0 into 0.0


def _finite_numbers(where: str, seq) -> list[float]:
    try:
        out = [float(x) for x in seq]
    except (TypeError, ValueError):
        raise CurriculumError(f"{where}: expected numbers, got {seq!r}") from None
    if not all(math.isfinite(x) for x in out):
        raise CurriculumError(f"{where}: values must be finite, got {seq!r}")
    return out


def _parse_sub(d: Mapping, fields: tuple[str, ...], units: tuple[str, ...], where: str) -> SubCurriculum:
    if not isinstance(d, Mapping) or not isinstance(d.get("label"), str) or not d["label"]:
        raise CurriculumError(f"{where}: a sub-curriculum needs a non-empty 'label', got {d!r}")
    label = d["label"]
    where = f"{where} {label}"
    kinds = [k for k in ("list", "grid", "range") if k in d]
    if len(kinds) != 1:
        raise CurriculumError(f"{where}: give exactly one of 'list', 'grid', 'range', got {sorted(d)}")
    n = len(fields)
    scale = [(_UNITS[u][1], _UNITS[u][2]) for u in units]

    def si(vec: Sequence[float]) -> tuple[float, ...]:
        return tuple(_round(v * s + o) for v, (s, o) in zip(vec, scale))

    kind = kinds[0]
    if kind == "grid":
        if n != 1:
            raise CurriculumError(f"{where}: 'grid' is for single-field parameters; use 'list'")
        g = d["grid"]
        if not isinstance(g, Sequence) or len(g) != 3:
            raise CurriculumError(f"{where}: 'grid' must be [start, stop, step], got {g!r}")
        start, stop, step = _finite_numbers(where, g)
        if step <= 0 or stop < start:
            raise CurriculumError(f"{where}: 'grid' needs step > 0 and stop >= start, got {g!r}")
        count = (stop - start) / step
        if abs(count - round(count)) > 1e-6:
            raise CurriculumError(f"{where}: grid stop - start = {stop - start} is not a multiple of {step}")
        raw = [[start + k * step] for k in range(int(round(count)) + 1)]
        kind, values = "list", raw
    elif kind == "list":
        values = d["list"]
        if not isinstance(values, Sequence) or isinstance(values, str) or len(values) == 0:
            raise CurriculumError(f"{where}: 'list' must be a non-empty list, got {values!r}")
        if n == 1:
            values = [[v] if not isinstance(v, Sequence) else v for v in values]
        for v in values:
            if not isinstance(v, Sequence) or len(v) != n:
                raise CurriculumError(f"{where}: each list value needs {n} numbers (fields {fields}), got {v!r}")
    if kind == "list":
        vals = tuple(dict.fromkeys(si(_finite_numbers(where, v)) for v in values))
        sub = SubCurriculum(label, "list", values=vals, printed=d.get("printed"), note=d.get("note"))
    else:
        r = d["range"]
        if not isinstance(r, Sequence) or len(r) != 2:
            raise CurriculumError(f"{where}: 'range' must be [lo, hi], got {r!r}")
        lo, hi = (r[0], r[1]) if n > 1 else ([r[0]], [r[1]])
        if not (isinstance(lo, Sequence) and isinstance(hi, Sequence) and len(lo) == n and len(hi) == n):
            raise CurriculumError(f"{where}: 'range' bounds need {n} numbers each (fields {fields}), got {r!r}")
        lo, hi = si(_finite_numbers(where, lo)), si(_finite_numbers(where, hi))
        for f, a, b in zip(fields, lo, hi):
            if a > b:
                raise CurriculumError(f"{where}: range lo > hi for field {f} ({a} > {b})")
            if _categorical(f) and a != b:
                raise CurriculumError(f"{where}: field {f} is categorical; a range must fix it (lo == hi)")
        sub = SubCurriculum(label, "range", lo=lo, hi=hi, printed=d.get("printed"), note=d.get("note"))
    _check_categorical_values(sub, fields, where)
    return sub


def _check_categorical_values(sub: SubCurriculum, fields: tuple[str, ...], where: str) -> None:
    rows = sub.values if sub.kind == "list" else (sub.lo,)
    for j, f in enumerate(fields):
        kind = _field_kind(f)
        for row in rows:
            x = row[j]
            if kind == "screw" and not (x == int(x) and 0 <= x < _task.MAX_SCREWS):
                raise CurriculumError(
                    f"{where}: screw indices must be integers in 0..{_task.MAX_SCREWS - 1} "
                    f"(numbers 1..{_task.MAX_SCREWS}), got {x}")
            if kind == "flag" and x not in (0.0, 1.0):
                raise CurriculumError(f"{where}: {f} must be 0 or 1, got {x}")


def _parse_parameter(d: Mapping, where: str) -> Parameter:
    if not isinstance(d, Mapping) or not isinstance(d.get("key"), str):
        raise CurriculumError(f"{where}: a parameter needs a 'key', got {d!r}")
    where = f"{where} parameter {d['key']}"
    fields = tuple(d.get("fields", ()))
    units = tuple(d.get("units", ()))
    if not fields or len(units) != len(fields):
        raise CurriculumError(f"{where}: needs 'fields' and one unit per field, got {fields!r} / {units!r}")
    if len(set(fields)) != len(fields):
        raise CurriculumError(f"{where}: repeated field in {fields}")
    for f, u in zip(fields, units):
        if f not in FIELDS:
            raise CurriculumError(f"{where}: unknown field {f!r}; expected one of {FIELDS}")
        if u not in _UNITS:
            raise CurriculumError(f"{where}: unknown unit {u!r}; expected one of {tuple(_UNITS)}")
        if _UNITS[u][0] != _field_kind(f):
            raise CurriculumError(f"{where}: unit {u!r} does not fit field {f!r} ({_field_kind(f)})")
    if any(f in _SCREW_FIELDS for f in fields) and tuple(f for f in fields if f in _SCREW_FIELDS) != _SCREW_FIELDS:
        raise CurriculumError(f"{where}: screws are set as the pair ('initial_screw', 'target_screw')")
    subs_raw = d.get("subs")
    if not isinstance(subs_raw, Sequence) or len(subs_raw) == 0:
        raise CurriculumError(f"{where}: needs a non-empty 'subs' list")
    subs = tuple(_parse_sub(s, fields, units, where) for s in subs_raw)
    si_units = tuple(_UNITS[u][3] for u in units)
    param = Parameter(d["key"], str(d.get("name", d["key"])), fields, si_units, subs, d.get("note"))
    for s in subs:
        reason = _unexpressible(param, s)
        if reason:
            raise CurriculumError(f"{where} {s.label}: cannot be drawn by the installation env: {reason}")
    return param


def from_dict(data: Mapping, check_rules: bool = True) -> Curriculum:
    """Build and check a :class:`Curriculum` from its JSON form (see ``mjxassembly/data``).

    Raises :class:`CurriculumError` (a ``ValueError``) for an invalid tree or stage list, and,
    with ``check_rules``, for a :func:`validate` violation missing from
    ``acknowledged_violations`` or an acknowledgement that matches no violation.
    """
    if not isinstance(data, Mapping):
        raise CurriculumError(f"a curriculum is a JSON object, got {type(data).__name__}")
    name = str(data.get("name", "curriculum"))
    tasks_raw = data.get("top_tasks")
    if not isinstance(tasks_raw, Sequence) or len(tasks_raw) == 0:
        raise CurriculumError(f"{name}: needs a non-empty 'top_tasks' list")
    tasks = []
    for i, t in enumerate(tasks_raw):
        if not isinstance(t, Mapping):
            raise CurriculumError(f"{name}: top task {i} must be an object")
        hw = t.get("hardware")
        if hw not in _task.HARDWARE:
            raise CurriculumError(f"{name}: top task {i}: unknown hardware {hw!r}; expected one of {_task.HARDWARE}")
        where = f"{name} top task {t.get('key', i)}"
        params_raw = t.get("parameters")
        if not isinstance(params_raw, Sequence) or len(params_raw) == 0:
            raise CurriculumError(f"{where}: needs a non-empty 'parameters' list")
        params = tuple(_parse_parameter(p, where) for p in params_raw)
        seen: dict[str, str] = {}
        for p in params:
            for f in p.fields:
                if f in seen:
                    raise CurriculumError(f"{where}: parameters {seen[f]} and {p.key} both set field {f}")
                seen[f] = p.key
        tasks.append(TopTask(str(t.get("key", hw)), str(t.get("name", hw)), hw, params))
    hardware = [t.hardware for t in tasks]
    if len(set(hardware)) != len(hardware):
        raise CurriculumError(f"{name}: a hardware appears in two top tasks: {hardware}")
    keys = [p.key for t in tasks for p in t.parameters]
    if len(set(keys)) != len(keys):
        raise CurriculumError(f"{name}: duplicate parameter keys in {keys}")
    labels = [s.label for t in tasks for p in t.parameters for s in p.subs]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise CurriculumError(f"{name}: duplicate sub-curriculum labels {dup}")

    stages_raw = data.get("stages")
    if not isinstance(stages_raw, Sequence) or len(stages_raw) == 0:
        raise CurriculumError(f"{name}: needs a non-empty 'stages' list")
    owner = {s.label: (ti, p) for ti, t in enumerate(tasks) for p in t.parameters for s in p.subs}
    stages = []
    for i, st in enumerate(stages_raw):
        if not isinstance(st, Mapping) or not isinstance(st.get("subs"), Sequence) or not st["subs"]:
            raise CurriculumError(f"{name}: stage {i + 1} needs a non-empty 'subs' list")
        sname = str(st.get("name", i + 1))
        try:
            float(sname)
        except ValueError:
            raise CurriculumError(f"{name}: stage names are numbers (an inserted stage gets the midpoint), got {sname!r}") from None
        where = f"{name} stage {sname}"
        per_param: dict[str, str] = {}
        active: set[int] = set()
        for label in st["subs"]:
            if label not in owner:
                raise CurriculumError(f"{where}: unknown sub-curriculum {label!r}")
            ti, p = owner[label]
            if p.key in per_param:
                raise CurriculumError(f"{where}: parameter {p.key} appears twice ({per_param[p.key]}, {label})")
            per_param[p.key] = label
            active.add(ti)
        for ti in sorted(active):
            missing = [p.key for p in tasks[ti].parameters if p.key not in per_param]
            if missing:
                raise CurriculumError(f"{where}: top task {tasks[ti].key} is active but parameters {missing} have no sub-curriculum")
        ordered = tuple(per_param[p.key] for t in tasks for p in t.parameters if p.key in per_param)
        stages.append(Stage(sname, ordered, st.get("printed"), st.get("note")))
    names = [s.name for s in stages]
    numbers = [s.number for s in stages]
    if len(set(numbers)) != len(numbers) or numbers != sorted(numbers):
        raise CurriculumError(f"{name}: stage names must be increasing numbers, got {names}")
    acks = tuple(str(a["id"]) if isinstance(a, Mapping) else str(a) for a in data.get("acknowledged_violations", ()))
    cur = Curriculum(
        name=name, title=str(data.get("title", name)), top_tasks=tuple(tasks), stages=tuple(stages),
        notes=tuple(data.get("notes", ())), acknowledged_violations=acks,
    )
    if check_rules:
        found = {v.id for v in validate(cur)}
        new = sorted(found - set(acks))
        stale = sorted(set(acks) - found)
        if new or stale:
            report = "; ".join(v.message for v in validate(cur) if v.id in new)
            raise CurriculumError(
                f"{name}: CGRLS rule check (Sec. 3.6.1) failed: unacknowledged violations {new} "
                f"({report}); acknowledgements matching nothing {stale}")
    return cur


def load(name: str | Path) -> Curriculum:
    """``"task1"`` / ``"task2"`` (the shipped Tables 3-4/3-5 and 3-6/3-7) or a JSON path.

    ``load("task1").stages`` has 8 stages, ``load("task2").stages`` 11.
    """
    if isinstance(name, str) and name in BUILTIN:
        text = resources.files("mjxassembly").joinpath("data", f"{name}.json").read_text()
    else:
        path = Path(name)
        if not path.is_file():
            raise ValueError(f"unknown curriculum {name!r}: expected one of {BUILTIN} or a JSON file")
        text = path.read_text()
    return from_dict(json.loads(text))


# ---------------------------------------------------------------------------------------------
# Encoding as an installation-env distribution
# ---------------------------------------------------------------------------------------------


def _grid(values: Sequence[float]) -> tuple[float, float, float] | None:
    """``(low, high, step)`` of an arithmetic grid (``step`` 0 for one value), else None."""
    v = sorted(set(values))
    if len(v) == 1:
        return (v[0], v[0], 0.0)
    steps = np.diff(v)
    if np.allclose(steps, steps[0], rtol=1e-6, atol=1e-9):
        return (v[0], v[-1], float((v[-1] - v[0]) / (len(v) - 1)))
    return None


def _encode_sub(param: Parameter, sub: SubCurriculum) -> dict[str, Any] | str:
    """Field assignments of one sub-curriculum, or the reason it cannot be encoded.

    Distribution fields -> ``(low, high, step)``; ``ur2_moves`` -> 0/1; the screw pair ->
    ``("screws", initial weights [6], target weights [6], TargetMode)``.
    """
    out: dict[str, Any] = {}
    fields = param.fields
    if sub.kind == "range":
        for j, f in enumerate(fields):
            if f in _SCREW_FIELDS:
                continue
            out[f] = float(sub.lo[j]) if f == "ur2_moves" else (sub.lo[j], sub.hi[j], 0.0)
        rows = {tuple(sub.lo)}
    else:
        rows = set(sub.values)
        plain = [j for j, f in enumerate(fields) if f not in _SCREW_FIELDS]
        per_field = [sorted({r[j] for r in rows}) for j in plain]
        n_screw_combos = len({tuple(r[j] for j, f in enumerate(fields) if f in _SCREW_FIELDS) for r in rows})
        if len(rows) != math.prod(len(v) for v in per_field) * max(n_screw_combos, 1):
            return "the list is not a product of per-field lists (the env draws fields independently)"
        for j, vals in zip(plain, per_field):
            f = fields[j]
            if f == "ur2_moves":
                if len(vals) != 1:
                    return "ur2_moves must be one value per sub-curriculum"
                out[f] = vals[0]
            else:
                g = _grid(vals)
                if g is None:
                    return f"the values of {f} are not an arithmetic grid: {vals}"
                out[f] = g
    if "initial_screw" in fields:
        ji, jt = fields.index("initial_screw"), fields.index("target_screw")
        pairs = {(int(r[ji]), int(r[jt])) for r in rows}
        init = sorted({i for i, _ in pairs})
        targets = sorted({t for _, t in pairs})
        w_init = np.zeros(_task.MAX_SCREWS)
        w_init[init] = 1.0
        w_target = np.zeros(_task.MAX_SCREWS)
        w_target[targets] = 1.0
        triple = {(i, t) for i in init for t in targets if i // 3 == t // 3}
        if all(i == t for i, t in pairs):
            mode = _task.TargetMode.SAME
        elif pairs == {(i, t) for i in init for t in targets}:
            mode = _task.TargetMode.ANY
        elif pairs == triple and all(any(i // 3 == t // 3 for t in targets) for i in init):
            mode = _task.TargetMode.SAME_TRIPLE
        else:
            return "the screw pairs are none of: same screw, any pair, pairs within a triple"
        out["screws"] = (w_init, w_target, mode)
    return out


def _unexpressible(param: Parameter, sub: SubCurriculum) -> str:
    enc = _encode_sub(param, sub)
    return enc if isinstance(enc, str) else ""


def _task_vector(curriculum: Curriculum, stage: Stage, task_index: int) -> np.ndarray:
    """The installation-env curriculum vector [144] of one top task in one stage (a task the
    stage does not use gets its first sub-curricula; :func:`choose` never picks it)."""
    task = curriculum.top_tasks[task_index]
    hw = task.hardware
    vec = np.array(_task.default_curriculum(), dtype=np.float64)
    weights = np.zeros(len(_task.HARDWARE))
    weights[_task.HARDWARE.index(hw)] = 1.0
    vec[_task.curriculum_slice(None, "hardware_weights")] = weights
    chosen = set(stage.subs)
    for p in task.parameters:
        sub = next((s for s in p.subs if s.label in chosen), p.subs[0])
        enc = _encode_sub(p, sub)
        assert not isinstance(enc, str), enc  # checked when the curriculum was built
        for f, value in enc.items():
            if f == "screws":
                w_init, w_target, mode = value
                vec[_task.curriculum_slice(hw, "initial_screws")] = w_init
                vec[_task.curriculum_slice(hw, "target_screws")] = w_target
                vec[_task.curriculum_slice(hw, "target_mode")] = float(mode)
            else:
                vec[_task.curriculum_slice(hw, f)] = value
    return vec.astype(np.float32)


# ---------------------------------------------------------------------------------------------
# CGRLS rules (Sec. 3.6.1)
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Violation:
    """One breach of a CGRLS rule; ``id`` is ``"rule:where"`` (e.g. ``"all_selected:C45"``)."""

    rule: str
    where: str
    message: str

    @property
    def id(self) -> str:
        return f"{self.rule}:{self.where}"


def stage_matrix(curriculum: Curriculum) -> np.ndarray:
    """Sub-curriculum index (0-based) per stage and flat parameter, -1 where the parameter's top
    task is not active. int ``[S, Q]``."""
    params = curriculum.parameters
    out = np.full((len(curriculum.stages), len(params)), -1, dtype=np.int64)
    for i, st in enumerate(curriculum.stages):
        for label in st.subs:
            q, k = curriculum.sub(label)
            out[i, q] = k
    return out


def _active(curriculum: Curriculum) -> np.ndarray:
    """bool ``[S, T]``: top task active in stage."""
    m = stage_matrix(curriculum)
    task_of = np.array([t for t, _ in curriculum.parameters])
    return np.stack([(m[:, task_of == t] >= 0).any(axis=1) for t in range(len(curriculum.top_tasks))], axis=1)


def _introduced(active: np.ndarray) -> np.ndarray:
    """bool ``[S, T]``: the top task appears for the first time in this stage (not stage 0)."""
    seen = np.cumsum(active, axis=0) > 0
    before = np.zeros_like(seen)
    before[1:] = seen[:-1]
    out = active & ~before
    out[0] = False
    return out


def difficulty(curriculum: Curriculum) -> np.ndarray:
    """Difficulty of each stage: sum over parameters of the normalised sub-curriculum index
    ``k / (K - 1)`` (0 for the first sub-curriculum and for inactive top tasks, 1 for the
    last). float ``[S]``."""
    m = stage_matrix(curriculum)
    sizes = np.array([len(p.subs) for _, p in curriculum.parameters])
    norm = np.where(sizes > 1, np.maximum(m, 0) / np.maximum(sizes - 1, 1), 0.0)
    return norm.sum(axis=1)


def validate(curriculum: Curriculum, *, max_step_ratio: float = 2.0, min_advanced: int = 2) -> tuple[Violation, ...]:
    """Check the CGRLS rules of thesis Sec. 3.6.1 on the stage sequence.

    Rules (violation ids in brackets):

    * ``starts_easiest``: a top task enters with the first sub-curriculum of every parameter
      ("all sub-curricula start from the difficulty level C_xy1") [``starts_easiest:<param>``].
    * ``monotone``: no parameter steps back to an easier sub-curriculum [``monotone:<param>@<stage>``].
    * ``advance_before_complete``: within each top task, every parameter has been advanced at
      least once (at this stage or earlier) before any parameter reaches its last
      sub-curriculum ("all parameters had to be updated at least once before any parameter's
      sub-curriculum was completed") [``advance_before_complete:<param>``]. A parameter with
      two sub-curricula completes when first advanced, so the rule reads "at this stage or
      earlier" (inclusive); parameters with a single sub-curriculum are ignored.
    * ``all_selected``: every sub-curriculum is used by some stage ("repeated until every
      sub-curriculum was selected") [``all_selected:<label>``].
    * ``min_advanced``: each stage after the first advances at least ``min_advanced``
      parameters ("at least two parameters ... were picked to increase difficulty") or
      introduces a top task [``min_advanced:<stage>``].
    * ``harder``: each stage is harder than the one before -- :func:`difficulty` grows -- or
      introduces a top task [``harder:<stage>``].
    * ``even_steps``: "the increases in difficulty should be as even as possible": no
      difficulty step exceeds ``max_step_ratio`` times the mean step (stages introducing a top
      task excluded) [``even_steps:<stage>``].

    Returns the violations found (empty if none); :func:`from_dict` decides what to do.
    """
    out: list[Violation] = []
    stages = curriculum.stages
    m = stage_matrix(curriculum)
    params = curriculum.parameters
    active = _active(curriculum)
    intro = _introduced(active)
    for q, (t, p) in enumerate(params):
        idx = m[:, q]
        on = np.flatnonzero(idx >= 0)
        if on.size and idx[on[0]] != 0:
            out.append(Violation("starts_easiest", p.key, f"{p.key} enters at stage {stages[on[0]].name} with {p.subs[idx[on[0]]].label}, not {p.subs[0].label}"))
        for a, b in zip(on[:-1], on[1:]):
            if idx[b] < idx[a]:
                out.append(Violation("monotone", f"{p.key}@{stages[b].name}", f"{p.key} steps back from {p.subs[idx[a]].label} to {p.subs[idx[b]].label} at stage {stages[b].name}"))
        used = set(idx[on].tolist())
        for k, s in enumerate(p.subs):
            if k not in used:
                out.append(Violation("all_selected", s.label, f"{s.label} ({p.key}) is never selected"))
    for t, task in enumerate(curriculum.top_tasks):
        qs = [q for q, (tq, p) in enumerate(params) if tq == t and len(p.subs) > 1]
        first_adv = {q: (np.flatnonzero(m[:, q] > 0)[0] if (m[:, q] > 0).any() else math.inf) for q in qs}
        all_adv = max(first_adv.values(), default=0)
        for q in qs:
            p = params[q][1]
            reached = np.flatnonzero(m[:, q] == len(p.subs) - 1)
            if reached.size and reached[0] < all_adv:
                laggard = max(qs, key=lambda r: first_adv[r])
                when = "never" if all_adv == math.inf else f"first at stage {stages[int(all_adv)].name}"
                out.append(Violation(
                    "advance_before_complete", p.key,
                    f"{p.key} reaches its last sub-curriculum {p.subs[-1].label} at stage {stages[reached[0]].name}, "
                    f"before every parameter of {task.key} has been advanced ({params[laggard][1].key}: {when})"))
    d = difficulty(curriculum)
    steps = np.diff(d)
    for i in range(1, len(stages)):
        if intro[i].any():
            continue
        advanced = int(((m[i] > m[i - 1]) & (m[i - 1] >= 0)).sum())
        if advanced < min_advanced:
            out.append(Violation("min_advanced", stages[i].name, f"stage {stages[i].name} advances {advanced} parameter(s) (< {min_advanced})"))
        if steps[i - 1] <= 0:
            out.append(Violation("harder", stages[i].name, f"stage {stages[i].name} is not harder than stage {stages[i - 1].name} (difficulty {d[i - 1]:.3f} -> {d[i]:.3f})"))
    regular = np.array([i for i in range(1, len(stages)) if not intro[i].any()])
    if regular.size:
        mean = steps[regular - 1].mean()
        for i in regular:
            if steps[i - 1] > max_step_ratio * mean:
                out.append(Violation("even_steps", stages[i].name, f"stage {stages[i].name}: difficulty step {steps[i - 1]:.3f} > {max_step_ratio} x mean step {mean:.3f}"))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# Stall rule: an intermediate stage
# ---------------------------------------------------------------------------------------------


def _midway(param: Parameter, prev: SubCurriculum, cur: SubCurriculum) -> SubCurriculum | None:
    """A sub-curriculum between ``prev`` and ``cur`` (Sec. 3.6.1, Fig. 22's inserted C_112).

    Range target: bounds midway between ``prev``'s bounds (a list's min / max) and ``cur``'s.
    List to list: ``prev``'s values plus the half of ``cur``'s new values nearest to ``prev``
    ("the list truncated half-way"; ties at the cut are kept, so a symmetric list stays
    symmetric). Categorical fields (screws, the move flag) are never averaged. None when no
    such sub-curriculum exists or the env cannot draw it.
    """
    label = f"{prev.label}|{cur.label}"
    note = f"inserted by the stall rule between {prev.label} and {cur.label}"
    if cur.kind == "range":
        p_lo, p_hi = prev.bounds()
        lo = (p_lo + np.asarray(cur.lo)) / 2
        hi = (p_hi + np.asarray(cur.hi)) / 2
        for j, f in enumerate(param.fields):
            if _categorical(f) and not (p_lo[j] == p_hi[j] == cur.lo[j] == cur.hi[j]):
                return None
        mid = SubCurriculum(label, "range", lo=tuple(map(_round, lo)), hi=tuple(map(_round, hi)), note=note)
    elif prev.kind == "list":
        prev_set = set(prev.values)
        new = [v for v in cur.values if v not in prev_set]
        if not new:
            return None
        p = np.asarray(prev.values)
        dist = np.array([np.min(np.linalg.norm(p - np.asarray(v), axis=1)) for v in new])
        cut = np.sort(dist)[math.ceil(len(new) / 2) - 1]
        chosen = {v for v, dv in zip(new, dist) if dv <= cut + 1e-12}
        values = tuple(v for v in cur.values if v in prev_set or v in chosen)
        values += tuple(v for v in prev.values if v not in set(cur.values))
        mid = SubCurriculum(label, "list", values=values, note=note)
    else:
        return None
    if _unexpressible(param, mid):
        return None
    return mid


def with_insertions(curriculum: Curriculum, insertions: Sequence[int]) -> Curriculum:
    """``curriculum`` after the stall insertions of a run (`CurriculumState.insertions`: stage
    indices in order, -1 for free slots), e.g. to rebuild a checkpointed run's stages."""
    for index in insertions:
        if int(index) >= 0:
            new = insert_intermediate(curriculum, int(index))
            if new is None:
                raise CurriculumError(f"recorded insertion at stage {int(index)} cannot be replayed")
            curriculum = new
    return curriculum


def insert_intermediate(curriculum: Curriculum, index: int) -> Curriculum | None:
    """The curriculum with an intermediate stage inserted before stage ``index`` (0-based).

    Every parameter that changes from stage ``index - 1`` to ``index`` gets a sub-curriculum
    midway between the two (:func:`_midway`, inserted into the parameter's list) or, where none
    exists, keeps its previous one; if that leaves the new stage equal to a neighbour, the
    first half of the changing parameters advance fully and the rest stay. A top task entering
    at ``index`` enters at the new stage. The new stage is named by the midpoint of its
    neighbours' numbers ("2.5"). Returns None when no intermediate exists (``index`` 0, or a
    single changing parameter that cannot be split).
    """
    if not 0 <= index < len(curriculum.stages):
        raise ValueError(f"stage index {index} out of range for {len(curriculum.stages)} stages")
    if index == 0:
        return None
    prev, cur = curriculum.stages[index - 1], curriculum.stages[index]
    params = curriculum.parameters
    p_of = {p.key: p for _, p in params}
    prev_sub = {curriculum.parameters[curriculum.sub(lb)[0]][1].key: lb for lb in prev.subs}
    cur_sub = {curriculum.parameters[curriculum.sub(lb)[0]][1].key: lb for lb in cur.subs}
    changed = [k for k in cur_sub if k in prev_sub and prev_sub[k] != cur_sub[k]]
    if not changed:
        return None
    sub_of = {s.label: s for _, p in params for s in p.subs}
    choice = dict(cur_sub)
    new_subs: dict[str, SubCurriculum] = {}
    for k in changed:
        mid = _midway(p_of[k], sub_of[prev_sub[k]], sub_of[cur_sub[k]])
        if mid is None or mid.same_content(sub_of[prev_sub[k]]):
            choice[k] = prev_sub[k]
        elif mid.same_content(sub_of[cur_sub[k]]):
            choice[k] = cur_sub[k]
        else:
            if mid.label in sub_of:
                raise CurriculumError(f"inserted sub-curriculum label {mid.label} already exists")
            choice[k] = mid.label
            new_subs[k] = mid
    if all(choice[k] == prev_sub[k] for k in changed) or all(choice[k] == cur_sub[k] for k in changed):
        if len(changed) < 2:
            return None
        half = math.ceil(len(changed) / 2)
        new_subs = {}
        for n, k in enumerate(changed):
            choice[k] = cur_sub[k] if n < half else prev_sub[k]
    number = (prev.number + cur.number) / 2
    stage = Stage(f"{number:g}", tuple(choice[p.key] for _, p in params if p.key in choice),
                  note=f"inserted by the stall rule between stages {prev.name} and {cur.name}")
    tasks = []
    for t in curriculum.top_tasks:
        ps = []
        for p in t.parameters:
            if p.key in new_subs:
                at = p.index(cur_sub[p.key])
                p = dataclasses.replace(p, subs=p.subs[:at] + (new_subs[p.key],) + p.subs[at:])
            ps.append(p)
        tasks.append(dataclasses.replace(t, parameters=tuple(ps)))
    stages = curriculum.stages[:index] + (stage,) + curriculum.stages[index:]
    return dataclasses.replace(curriculum, top_tasks=tuple(tasks), stages=stages)


# ---------------------------------------------------------------------------------------------
# Device side
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Settings of a curriculum run (advancement, stall rule, task mixing, padding).

    Attributes:
        success_threshold: advance when the success rate over the last ``window`` episodes of
            the current stage reaches this (fraction in (0, 1]; the thesis lowers its learning
            rate at 0.75 and 0.95 and calls 0.95 the expected rate, Sec. 3.5.2, 4.1).
        window: episodes of the current stage in the success window; a stage advances only
            once it has run this many episodes.
        stall_episodes: a stage without a first success within this many of its episodes
            stalls and gets an intermediate stage inserted (thesis Sec. 3.6.1: 5,000).
        new_task_fraction: share of the envs playing the stage that introduces a top task that
            get the new task (thesis Sec. 4.4, Fig. 43: 60 % worked best); the rest share the
            older tasks uniformly. Replaying envs are outside it (with ``replay_fraction`` r,
            the new task gets ``(1 - r) * new_task_fraction`` of all envs). In other stages the
            active tasks are drawn uniformly.
        replay_fraction: share of the envs replaying a uniformly chosen earlier stage against
            catastrophic forgetting (Sec. 3.6.1 concept 4); their episodes do not count towards
            the current stage's window.
        spare_stages: stage slots reserved in the compiled tables for stall insertions (a run
            can insert at most this many stages without recompiling).
        new_task_explore: a top task that enters after the first stage plays uniformly random
            actions until it has this many successes (0: off; see
            :meth:`CurriculumHook.explore`), the exploration a run's first task gets before
            ``learning_starts``. Without it a policy trained on the earlier tasks applies their
            habit to the new one: in Task 2 it drove the cup into the sill in all 1,602 ramp
            episodes of stage 6 (benchmarks/RESULTS.md).
        new_task_explore_episodes: such a task also stops exploring once it has this many
            recorded episodes, whatever its successes (0: no bound). While a task explores,
            only its uniformly random explorers' episodes are recorded (scripted ones are not
            the policy's, see ``SACConfig.scripted_fraction``), so where random actions cannot
            reach the task the success rule alone may never end it: under the approach caps
            (``InstallationConfig.approach_speed_limit`` 0.04 m/s / ``approach_angular_limit``
            0.3 rad/s inside 50 mm, where the ramp's stage-6 starts lie) the ramp had 1
            success in 4,353 random episodes and explored until the run ended, 1.2M env steps
            later (benchmarks/RESULTS.md, Task 2, twenty-ninth session). Without caps the ramp
            reached 10 successes after 748-1,674 of its episodes (seed 1, twenty-fourth
            session); the default bound lies above that, so it should rarely end an exploration
            the success rule would have ended.
        lr_from_stage: the SAC learning-rate strategy (thesis Sec. 3.5.2: lowered when the
            success over the last 100 episodes passes 0.75 and 0.95) reads the last
            ``success_window`` episodes of the current stage (:meth:`CurriculumHook.lr_success`),
            as in the thesis, which had no replay. False: the trainer's window of all episodes,
            in which the replayed, already learnt stages raise the rate: in Task 2's final stage
            it passed 0.95 and cut the rate to 3e-5 while the ramp and hinge track stood at
            0.77 / 0.85 (benchmarks/RESULTS.md).
    """

    success_threshold: float = 0.9
    window: int = 1000
    stall_episodes: int = 5000
    new_task_fraction: float = 0.6
    replay_fraction: float = 0.2
    spare_stages: int = 8
    new_task_explore: int = 10
    new_task_explore_episodes: int = 2000
    lr_from_stage: bool = True

    def __post_init__(self):
        if not 0.0 < self.success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {self.success_threshold}")
        for name in ("window", "stall_episodes"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive int, got {getattr(self, name)!r}")
        if not 0.0 <= self.new_task_fraction <= 1.0:
            raise ValueError(f"new_task_fraction must be in [0, 1], got {self.new_task_fraction}")
        if not 0.0 <= self.replay_fraction < 1.0:
            raise ValueError(f"replay_fraction must be in [0, 1), got {self.replay_fraction}")
        for name in ("spare_stages", "new_task_explore", "new_task_explore_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an int >= 0, got {value!r}")


@flax.struct.dataclass
class CurriculumTables:
    """A curriculum compiled for the device (:func:`compile_tables`); ``S`` = stage slots
    (stages + spare), ``T`` = top tasks. Rows past ``n_stages`` are padding.

    Attributes:
        vectors: installation-env curriculum vector per stage and top task, f32 ``[S, T, 144]``.
        active: top task active in the stage, bool ``[S, T]``.
        introduced: top task appears for the first time in the stage, bool ``[S, T]``.
        stage_numbers: the stages' names as numbers (inserted stages: midpoints), f32 ``[S]``.
        n_stages: stages in use, int32 ``[]``.
        task_hardware: env hardware id of each top task, int32 ``[T]``.
        success_threshold, new_task_fraction, replay_fraction: from the config, f32 ``[]``.
        stall_episodes: from the config, int32 ``[]``.
    """

    vectors: jax.Array
    active: jax.Array
    introduced: jax.Array
    stage_numbers: jax.Array
    n_stages: jax.Array
    task_hardware: jax.Array
    success_threshold: jax.Array
    new_task_fraction: jax.Array
    replay_fraction: jax.Array
    stall_episodes: jax.Array


def compile_tables(curriculum: Curriculum, config: CurriculumConfig, max_stages: int | None = None) -> CurriculumTables:
    """Host-side: :class:`CurriculumTables` with ``max_stages`` stage slots (default: the
    stages plus ``config.spare_stages``). Recompiling a curriculum with inserted stages at the
    same ``max_stages`` gives arrays of the same shapes, so jitted code does not recompile."""
    n = len(curriculum.stages)
    size = n + config.spare_stages if max_stages is None else max_stages
    if n > size:
        raise ValueError(f"{n} stages do not fit {size} stage slots")
    n_tasks = len(curriculum.top_tasks)
    vectors = np.zeros((size, n_tasks, _task.CURRICULUM_SIZE), np.float32)
    for i, st in enumerate(curriculum.stages):
        for t in range(n_tasks):
            vectors[i, t] = _task_vector(curriculum, st, t)
    active = np.zeros((size, n_tasks), bool)
    active[:n] = _active(curriculum)
    introduced = np.zeros((size, n_tasks), bool)
    introduced[:n] = _introduced(active[:n])
    numbers = np.zeros(size, np.float32)
    numbers[:n] = [st.number for st in curriculum.stages]
    return CurriculumTables(
        vectors=jnp.asarray(vectors),
        active=jnp.asarray(active),
        introduced=jnp.asarray(introduced),
        stage_numbers=jnp.asarray(numbers),
        n_stages=jnp.asarray(n, jnp.int32),
        task_hardware=jnp.asarray([_task.HARDWARE.index(h) for h in curriculum.hardware], jnp.int32),
        success_threshold=jnp.asarray(config.success_threshold, jnp.float32),
        new_task_fraction=jnp.asarray(config.new_task_fraction, jnp.float32),
        replay_fraction=jnp.asarray(config.replay_fraction, jnp.float32),
        stall_episodes=jnp.asarray(config.stall_episodes, jnp.int32),
    )


@flax.struct.dataclass
class CurriculumState:
    """Where a run stands (a pytree; lives in the trainer state and is checkpointed).

    ``N`` envs, ``W`` window length, ``T`` top tasks, ``S`` stage slots, ``K`` spare slots.

    Attributes:
        stage: current stage index, int32 ``[]``.
        stage_episodes: episodes of the current stage recorded so far, int32 ``[]``.
        stage_successes: their successes, int32 ``[]``.
        first_success: 1-based episode count of the stage's first success (0: none yet).
        window_success: outcomes of the last ``W`` current-stage episodes (ring), bool ``[W]``.
        window_task: their top task (-1: empty slot), int32 ``[W]``.
        window_cause: their end cause, the env's ``metrics["failure_cause"]`` (0 for success or
            an env without causes), int32 ``[W]``.
        window_write: next ring slot, int32 ``[]``.
        env_stage, env_task: stage and top task of each env's running episode, int32 ``[N]``.
        pending_stage, pending_task: those of the vector each env holds for a later episode
            (equal to the running ones for envs reset straight from their vector), int32 ``[N]``.
        task_episodes, task_successes: all recorded episodes / successes per top task
            (replays included), int32 ``[T]``.
        episodes: all recorded episodes, int32 ``[]``.
        stage_start_episode: ``episodes`` when each stage slot was entered (-1: not yet),
            int32 ``[S]``.
        insertions: stage index of each stall insertion so far, in order (-1: free), int32
            ``[K]``; lets a resumed run rebuild its curriculum.
    """

    stage: jax.Array
    stage_episodes: jax.Array
    stage_successes: jax.Array
    first_success: jax.Array
    window_success: jax.Array
    window_task: jax.Array
    window_cause: jax.Array
    window_write: jax.Array
    env_stage: jax.Array
    env_task: jax.Array
    pending_stage: jax.Array
    pending_task: jax.Array
    task_episodes: jax.Array
    task_successes: jax.Array
    episodes: jax.Array
    stage_start_episode: jax.Array
    insertions: jax.Array


def init_state(tables: CurriculumTables, config: CurriculumConfig, n_envs: int) -> CurriculumState:
    """Stage 0, empty window; every env assigned stage 0 / top task 0 until :func:`assign`."""
    size, n_tasks = tables.active.shape
    zero = jnp.zeros((), jnp.int32)
    envs = jnp.zeros((n_envs,), jnp.int32)
    return CurriculumState(
        stage=zero, stage_episodes=zero, stage_successes=zero, first_success=zero,
        window_success=jnp.zeros((config.window,), bool),
        window_task=jnp.full((config.window,), -1, jnp.int32),
        window_cause=jnp.zeros((config.window,), jnp.int32),
        window_write=zero,
        env_stage=envs, env_task=envs, pending_stage=envs, pending_task=envs,
        task_episodes=jnp.zeros((n_tasks,), jnp.int32),
        task_successes=jnp.zeros((n_tasks,), jnp.int32),
        episodes=zero,
        stage_start_episode=jnp.full((size,), -1, jnp.int32).at[0].set(0),
        insertions=jnp.full((config.spare_stages,), -1, jnp.int32),
    )


def _choose_one(tables: CurriculumTables, current: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    key_replay, key_stage, key_task = jax.random.split(key, 3)
    replay = (jax.random.uniform(key_replay) < tables.replay_fraction) & (current > 0)
    earlier = jax.random.randint(key_stage, (), 0, jnp.maximum(current, 1))
    stage = jnp.where(replay, earlier, current)
    active = tables.active[stage]
    new = tables.introduced[stage] & active
    old = active & ~new
    n_new, n_old = jnp.sum(new), jnp.sum(old)
    f = tables.new_task_fraction
    mixed = jnp.where(new, f / jnp.maximum(n_new, 1), (1.0 - f) / jnp.maximum(n_old, 1)) * active
    uniform = active / jnp.maximum(jnp.sum(active), 1)
    weights = jnp.where((n_new > 0) & (n_old > 0), mixed, uniform)
    task = jax.random.categorical(key_task, jnp.log(weights)).astype(jnp.int32)
    return stage.astype(jnp.int32), task


def choose(tables: CurriculumTables, state: CurriculumState, key: jax.Array, n_envs: int) -> tuple[jax.Array, jax.Array]:
    """Stage and top task for ``n_envs`` envs (static): the current stage, or with probability
    ``replay_fraction`` a uniformly chosen earlier one; the top task uniformly among the
    stage's active ones, except in a stage introducing a task, where the new task(s) get
    ``new_task_fraction`` of the envs. Returns int32 ``([n_envs], [n_envs])``."""
    keys = jax.random.split(key, n_envs)
    return jax.vmap(_choose_one, (None, None, 0))(tables, state.stage, keys)


def sample(tables: CurriculumTables, state: CurriculumState, key: jax.Array, n_envs: int) -> jax.Array:
    """Installation-env curriculum vectors for ``n_envs`` envs (static), f32 ``[n_envs, 144]``:
    each env's (stage, top task) from :func:`choose` and that pair's vector, from which the
    env draws its initial conditions at reset. Pure; jit-safe."""
    stage, task = choose(tables, state, key, n_envs)
    return tables.vectors[stage, task]


def assign(tables: CurriculumTables, state: CurriculumState, key: jax.Array, mask: jax.Array,
           immediate: bool = True, reused: jax.Array | None = None) -> tuple[jax.Array, CurriculumState]:
    """New vectors for the envs in ``mask`` (bool ``[N]``); returns ``(vectors [N, 144], state)``.

    Rows outside ``mask`` are fresh draws too; use them only where ``mask`` is set.
    ``immediate`` (static): True if the masked envs start their next episode from the new
    vector (a reset with it). False for an auto-resetting env that has already started its
    next episode from the vector it held (its vector is then replaced with ``set_curriculum``):
    the running episode takes the pending assignment -- or keeps the previous one where
    ``reused`` (bool ``[N]``) says the env restarted from the previous episode's start -- and
    the new one becomes pending.
    """
    stage, task = choose(tables, state, key, mask.shape[0])
    vectors = tables.vectors[stage, task]
    if immediate:
        env_stage, env_task = stage, task
    else:
        keep = jnp.zeros_like(mask) if reused is None else jnp.asarray(reused) > 0
        env_stage = jnp.where(keep, state.env_stage, state.pending_stage)
        env_task = jnp.where(keep, state.env_task, state.pending_task)
    state = state.replace(
        env_stage=jnp.where(mask, env_stage, state.env_stage),
        env_task=jnp.where(mask, env_task, state.env_task),
        pending_stage=jnp.where(mask, stage, state.pending_stage),
        pending_task=jnp.where(mask, task, state.pending_task),
    )
    return vectors, state


def _window_rate(state: CurriculumState) -> jax.Array:
    filled = jnp.minimum(state.stage_episodes, state.window_success.shape[0])
    return jnp.sum(state.window_success) / jnp.maximum(filled, 1)


def _empty_window(state: CurriculumState) -> dict[str, jax.Array]:
    """The window fields of a stage that starts afresh (``state.replace(**...)``)."""
    return dict(
        window_success=jnp.zeros_like(state.window_success),
        window_task=jnp.full_like(state.window_task, -1),
        window_cause=jnp.zeros_like(state.window_cause),
        window_write=jnp.zeros_like(state.window_write),
    )


def _enter_stage(state: CurriculumState, stage: jax.Array) -> CurriculumState:
    zero = jnp.zeros((), jnp.int32)
    return state.replace(
        stage=stage.astype(jnp.int32), stage_episodes=zero, stage_successes=zero, first_success=zero,
        **_empty_window(state),
        stage_start_episode=state.stage_start_episode.at[stage].set(state.episodes),
    )


def record(tables: CurriculumTables, state: CurriculumState, done: jax.Array, success: jax.Array,
           cause: jax.Array | None = None) -> tuple[CurriculumState, jax.Array]:
    """Count the episodes that ended this step and advance the stage if it is learnt.

    Args:
        done: bool/0-1 ``[N]``, the env's episode ended (leave out invalid transitions).
        success: bool/0-1 ``[N]``, it ended in success.
        cause: ``[N]`` integer code of why it ended (the installation env's ``FailureCause``),
            kept in the window for :func:`metrics`; None records 0.

    Only episodes of the current stage (``env_stage == stage``; not replays, not episodes
    begun before the last advance) enter the window. After ``window`` such episodes, a window
    success rate of at least ``success_threshold`` moves to the next stage (if any) with an
    empty window. Returns ``(state, advanced)``, ``advanced`` bool ``[]``. Pure; jit-safe.
    """
    done = jnp.asarray(done) > 0
    success = (jnp.asarray(success) > 0) & done
    size = state.window_success.shape[0]
    n_tasks = state.task_episodes.shape[0]
    hot = (state.env_task[:, None] == jnp.arange(n_tasks)) & done[:, None]
    cur = done & (state.env_stage == state.stage)
    cur_i = cur.astype(jnp.int32)
    rank = jnp.cumsum(cur_i) - 1
    n_new = jnp.sum(cur_i)
    keep = cur & (rank >= n_new - size)
    slot = jnp.where(keep, (state.window_write + rank) % size, size)
    hit = cur & success
    first_rank = jnp.min(jnp.where(hit, rank, jnp.iinfo(jnp.int32).max))
    first = jnp.where((state.first_success == 0) & jnp.any(hit), state.stage_episodes + first_rank + 1, state.first_success)
    new = state.replace(
        stage_episodes=state.stage_episodes + n_new,
        stage_successes=state.stage_successes + jnp.sum(hit.astype(jnp.int32)),
        first_success=first.astype(jnp.int32),
        window_success=state.window_success.at[slot].set(success, mode="drop"),
        window_task=state.window_task.at[slot].set(state.env_task, mode="drop"),
        window_cause=state.window_cause.at[slot].set(
            jnp.zeros_like(state.env_task) if cause is None else jnp.asarray(cause).astype(jnp.int32),
            mode="drop"),
        window_write=(state.window_write + n_new) % size,
        task_episodes=state.task_episodes + jnp.sum(hot, axis=0, dtype=jnp.int32),
        task_successes=state.task_successes + jnp.sum(hot & success[:, None], axis=0, dtype=jnp.int32),
        episodes=state.episodes + jnp.sum(done.astype(jnp.int32)),
    )
    advance = (
        (new.stage_episodes >= size)
        & (_window_rate(new) >= tables.success_threshold)
        & (new.stage + 1 < tables.n_stages)
    )
    entered = _enter_stage(new, new.stage + 1)
    out = jax.tree.map(lambda a, b: jnp.where(advance, a, b), entered, new)
    return out, advance


def recent_success(state: CurriculumState, n: int) -> tuple[jax.Array, jax.Array]:
    """``(success rate, full)`` of the last ``n`` episodes of the current stage (at most the
    window's length); ``full`` (bool ``[]``) once the stage has run that many."""
    size = state.window_success.shape[0]
    n = min(int(n), size)
    slots = (state.window_write - 1 - jnp.arange(n)) % size
    filled = jnp.minimum(state.stage_episodes, n)
    rate = jnp.sum(state.window_success[slots]) / jnp.maximum(filled, 1)
    return rate, state.stage_episodes >= n


def stalled(tables: CurriculumTables, state: CurriculumState) -> jax.Array:
    """bool ``[]``: the current stage has run ``stall_episodes`` episodes without a success."""
    return (state.stage_episodes >= tables.stall_episodes) & (state.stage_successes == 0)


def success_by_task(state: CurriculumState) -> tuple[jax.Array, jax.Array]:
    """Success rate and episode count per top task over the current window, f32 / int32 ``[T]``
    (rate 0 where a task has no episode in the window)."""
    n_tasks = state.task_episodes.shape[0]
    hot = state.window_task[:, None] == jnp.arange(n_tasks)
    count = jnp.sum(hot, axis=0, dtype=jnp.int32)
    wins = jnp.sum(hot & state.window_success[:, None], axis=0)
    return wins / jnp.maximum(count, 1), count


def metrics(tables: CurriculumTables, state: CurriculumState, hardware: Sequence[str],
            causes: Mapping[int, str] | None = None) -> dict[str, jax.Array]:
    """Scalars to log (jit-safe); ``hardware`` (static) names the top tasks.

    ``stage`` (index), ``stage_number`` (its name as a number; what :func:`stage_change_markers`
    reads), ``success_rate`` (window), ``window_episodes``, ``stage_episodes``, ``stalled``,
    ``episodes``, and per hardware ``success_rate/<hw>``, ``window_episodes/<hw>`` (window) and
    ``episodes/<hw>``, ``successes/<hw>`` (whole run, replays included). With ``causes``
    (static, code -> name), ``ended/<name>``: the share of the window's episodes that ended
    with that cause, to tell why a stage does not advance.
    """
    rate, count = success_by_task(state)
    out = {
        "stage": state.stage.astype(jnp.float32),
        "stage_number": tables.stage_numbers[state.stage],
        "success_rate": _window_rate(state),
        "window_episodes": jnp.minimum(state.stage_episodes, state.window_success.shape[0]).astype(jnp.float32),
        "stage_episodes": state.stage_episodes.astype(jnp.float32),
        "stalled": stalled(tables, state).astype(jnp.float32),
        "episodes": state.episodes.astype(jnp.float32),
    }
    for t, hw in enumerate(hardware):
        out[f"success_rate/{hw}"] = rate[t]
        out[f"window_episodes/{hw}"] = count[t].astype(jnp.float32)
        out[f"episodes/{hw}"] = state.task_episodes[t].astype(jnp.float32)
        out[f"successes/{hw}"] = state.task_successes[t].astype(jnp.float32)
    filled = state.window_task >= 0
    for code, name in (causes or {}).items():
        hits = jnp.sum(filled & (state.window_cause == code))
        out[f"ended/{name}"] = hits / jnp.maximum(jnp.sum(filled), 1)
    return out


def explore_mask(tables: CurriculumTables, state: CurriculumState, successes: int,
                 episodes: int = 0) -> jax.Array | None:
    """Envs (bool ``[N]``) playing a top task absent from the first stage that has fewer than
    ``successes`` recorded successes and (``episodes`` > 0) fewer than ``episodes`` recorded
    episodes (None if ``successes`` is 0)."""
    if successes <= 0:
        return None
    need = ~tables.active[0] & (state.task_successes < successes)  # [T]
    if episodes > 0:
        need = need & (state.task_episodes < episodes)
    return need[state.env_task]  # env_task is always a top task (init_state: 0)


def shift_for_insertion(state: CurriculumState, index: int) -> CurriculumState:
    """State after a stage was inserted at ``index`` (the current stage): the run continues in
    the inserted stage with an empty window; assignments to stages at or after ``index``
    move up by one, so episodes drawn from the stalled stage do not count for the new one."""
    zero = jnp.zeros((), jnp.int32)
    shift = lambda s: jnp.where(s >= index, s + 1, s)  # noqa: E731
    starts = state.stage_start_episode
    starts = jnp.concatenate([starts[:index + 1], starts[index:-1]]).at[index + 1].set(-1)
    free = jnp.argmax(state.insertions < 0)
    return state.replace(
        stage=jnp.asarray(index, jnp.int32), stage_episodes=zero, stage_successes=zero, first_success=zero,
        **_empty_window(state),
        env_stage=shift(state.env_stage), pending_stage=shift(state.pending_stage),
        stage_start_episode=starts.at[index].set(state.episodes),
        insertions=state.insertions.at[free].set(index),
    )


# ---------------------------------------------------------------------------------------------
# SAC glue
# ---------------------------------------------------------------------------------------------


@flax.struct.dataclass
class CurriculumCarry:
    """The trainer's ``extra`` pytree: tables (replaced on the host after a stall insertion,
    same shapes), state, every env's current vector ``[N, 144]`` and a PRNG key."""

    tables: CurriculumTables
    state: CurriculumState
    vectors: jax.Array
    key: jax.Array


class CurriculumHook:
    """A curriculum for :mod:`mjxassembly.sac.train` (its ``EpisodeHook`` protocol).

    ``init``, ``reset``, ``update`` and ``metrics`` run inside the compiled epoch;
    ``after_chunk`` is host code to call between chunks (logging, the stall rule).

    ``set_curriculum``: for an env that resets itself, the function that hands an env (one,
    unbatched) its new vector, ``set_curriculum(state, vector) -> state`` --
    ``InstallationEnv.set_curriculum``. Such an env draws its next episode ahead from the
    vector it holds, so a vector handed over when an episode ends applies to the episode after
    next (see :func:`assign`). None: the trainer resets ended envs through :meth:`reset`, which
    uses the new vectors at once.

    ``causes``: code -> name of the env's ``metrics["failure_cause"]``
    (``installation_task.FAILURE_NAMES``); each gets a ``curriculum/ended/<name>`` share of the
    window in the logs.
    """

    def __init__(self, curriculum: Curriculum, config: CurriculumConfig, num_envs: int,
                 set_curriculum: Callable[[Any, jax.Array], Any] | None = None,
                 causes: Mapping[int, str] | None = None):
        self.curriculum = curriculum
        self.original = curriculum
        self.config = config
        self.num_envs = int(num_envs)
        self.set_curriculum = set_curriculum
        self.causes = dict(causes or {})
        self.env_resets_itself = set_curriculum is not None
        self.max_stages = len(curriculum.stages) + config.spare_stages
        self.hardware = curriculum.hardware
        self.history: list[dict[str, Any]] = []
        self.insertions: list[int] = []
        """Stage index of each stall insertion so far, in order (:func:`with_insertions` of
        ``original`` gives ``curriculum``), as of the last `after_chunk`, a resumed run's too."""
        self._last_stage: int | None = None
        self._unresolved: set[str] = set()

    # --- compiled -------------------------------------------------------------------------

    def init(self, key: jax.Array) -> CurriculumCarry:
        tables = compile_tables(self.original, self.config, self.max_stages)
        key_assign, key_run = jax.random.split(key)
        state = init_state(tables, self.config, self.num_envs)
        vectors, state = assign(tables, state, key_assign, jnp.ones((self.num_envs,), bool))
        return CurriculumCarry(tables, state, vectors, key_run)

    def reset(self, env, extra: CurriculumCarry, keys: jax.Array):
        """Fresh env states ``[N]`` from each env's current vector (``env.reset(key, vec)``)."""
        return jax.vmap(env.reset)(keys, extra.vectors)

    def eval_reset(self, env, extra: CurriculumCarry, keys: jax.Array):
        """Evaluation episodes ``[M]`` drawn from the current stage only: replay of earlier
        stages is off, so the evaluation return measures the stage being learnt. The key for
        the stage/task draw is folded from ``keys`` so evaluation does not consume the run's
        curriculum key."""
        tables = extra.tables.replace(replay_fraction=jnp.zeros_like(extra.tables.replay_fraction))
        key_choose = jax.random.fold_in(keys[0], 0x5EED)
        vectors = sample(tables, extra.state, key_choose, keys.shape[0])
        return jax.vmap(env.reset)(keys, vectors)

    def update(self, extra: CurriculumCarry, env_state, finished: jax.Array,
               metrics: Mapping[str, jax.Array], window: Any):
        """After each env step: record the finished episodes (``metrics["success"]``), advance
        if learnt, and draw new vectors for the envs whose episode ended (``env_state.done``,
        invalid transitions included), handing them over with ``env.set_curriculum`` if the env
        resets itself. Returns ``(extra, env_state, advanced)``; ``advanced`` (bool ``[]``)
        restarts the trainer's success window and learning rate."""
        del window
        success = metrics.get("success", jnp.zeros_like(finished))
        state, advanced = record(extra.tables, extra.state, finished, success,
                                 metrics.get("failure_cause"))
        ended = (jnp.asarray(finished) > 0) | (jnp.asarray(env_state.done) > 0)
        key, key_assign = jax.random.split(extra.key)
        vectors, state = assign(extra.tables, state, key_assign, ended, immediate=not self.env_resets_itself,
                                reused=metrics.get("reset_reused"))
        vectors = jnp.where(ended[:, None], vectors, extra.vectors)
        if self.env_resets_itself:
            fresh = jax.vmap(self.set_curriculum)(env_state, vectors)

            def where(n, o):
                m = ended.reshape(ended.shape + (1,) * (o.ndim - 1))
                return jnp.where(m, n, o)

            env_state = jax.tree.map(where, fresh, env_state)
        return CurriculumCarry(extra.tables, state, vectors, key), env_state, advanced

    def explore(self, extra: CurriculumCarry) -> jax.Array | None:
        """Envs (bool ``[N]``) whose running episode plays a top task that entered after the
        first stage and has fewer than ``config.new_task_explore`` successes and fewer than
        ``config.new_task_explore_episodes`` episodes so far: the trainer gives them
        exploration actions (``EpisodeHook.explore``). None when off."""
        return explore_mask(extra.tables, extra.state, self.config.new_task_explore,
                            self.config.new_task_explore_episodes)

    def lr_success(self, extra: CurriculumCarry, window) -> tuple[jax.Array, jax.Array]:
        """The rate the trainer's LR strategy reads (``EpisodeHook.lr_success``): with
        ``config.lr_from_stage``, the last ``len(window)`` episodes of the current stage
        (:func:`recent_success`; replays left out), else the trainer's own ``window``."""
        if not self.config.lr_from_stage:
            return window.success_rate(), window.full()
        return recent_success(extra.state, window.success.shape[0])

    def metrics(self, extra: CurriculumCarry) -> dict[str, jax.Array]:
        out = metrics(extra.tables, extra.state, self.hardware, self.causes)
        mask = self.explore(extra)
        if mask is not None:
            out["exploring"] = jnp.mean(mask.astype(jnp.float32))
        return out

    # --- host -----------------------------------------------------------------------------

    def after_chunk(self, extra: CurriculumCarry, env_steps: int) -> CurriculumCarry:
        """Host code between compiled chunks: log stage changes and apply the stall rule.

        A stalled stage (no success within ``stall_episodes``) gets an intermediate stage
        inserted (:func:`insert_intermediate`); the tables are rebuilt with the same shapes and
        the state moved to the new stage. On a resumed run, insertions recorded in the state
        are replayed on the original curriculum first. Appends events to ``history``.
        """
        state = jax.device_get(extra.state)
        done_ins = [int(i) for i in np.asarray(state.insertions) if i >= 0]
        if len(done_ins) != len(self.curriculum.stages) - len(self.original.stages):
            self.curriculum = with_insertions(self.original, done_ins)
        self.insertions = done_ins
        stage = int(state.stage)
        episodes = int(state.episodes)
        if self._last_stage is None:
            self._event("start", env_steps, episodes, stage)
        elif stage != self._last_stage:
            for s in range(self._last_stage + 1, stage + 1):
                self._event("advance", env_steps, int(state.stage_start_episode[s]), s)
        self._last_stage = stage
        if bool(stalled(extra.tables, state)):
            name = self.curriculum.stages[stage].name
            new = insert_intermediate(self.curriculum, stage) if len(self.curriculum.stages) < self.max_stages else None
            if new is None:
                if name not in self._unresolved:
                    self._unresolved.add(name)
                    self._event("stall_unresolved", env_steps, episodes, stage)
                    _log.warning("stage %s stalled (no success in %d episodes) and no intermediate stage can be inserted",
                                 name, int(state.stage_episodes))
            else:
                self.curriculum = new
                self.insertions = [*self.insertions, stage]
                tables = compile_tables(new, self.config, self.max_stages)
                state = shift_for_insertion(extra.state, stage)
                extra = CurriculumCarry(tables, state, extra.vectors, extra.key)
                self._event("insert", env_steps, episodes, stage)
                _log.info("stage %s stalled: inserted stage %s", name, new.stages[stage].name)
        return extra

    def final_stage_score(self, metrics: Mapping[str, float]) -> float | None:
        """A chunk's score for keeping the best actor (`mjxassembly.sac.BestPolicy`): the
        lowest of the per-hardware success windows (``curriculum/success_rate/<hw>`` of the
        host ``metrics`` that ``sac.train`` reports) once the run is in the last stage (stall
        insertions counted) and the stage window holds ``config.window`` episodes; None
        before. The kept actor is then the one whose worst hardware did best."""
        if int(metrics.get("curriculum/stage", -1)) != len(self.curriculum.stages) - 1:
            return None
        if metrics.get("curriculum/window_episodes", 0.0) < self.config.window:
            return None
        rates = [metrics.get(f"curriculum/success_rate/{hw}", math.nan) for hw in self.hardware]
        return None if any(r != r for r in rates) else float(min(rates))

    def _event(self, kind: str, env_steps: int, episodes: int, stage: int) -> None:
        st = self.curriculum.stages[stage]
        self.history.append({
            "event": kind, "env_steps": int(env_steps), "episodes": int(episodes), "stage": stage,
            "stage_name": st.name, "curriculum/stage_number": st.number,
        })
        if kind in ("start", "advance"):
            _log.info("env step %d (episode %d): curriculum stage %s", env_steps, episodes, st.name)


# ---------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------


def stage_change_markers(history: Sequence[Mapping[str, Any]], step_key: str = "env_steps",
                         stage_key: str = "curriculum/stage_number") -> tuple[list[float], list[str]]:
    """Where the stage changes in a logged history: ``(steps, labels)``.

    ``history``: rows in step order, each with ``step_key`` and ``stage_key`` (the metrics
    rows that ``progress_fn`` receives, a CSV read back, or :attr:`CurriculumHook.history`).
    The first row and every row whose stage differs from the previous one give a marker
    labelled ``"stage <number>"``. Rows without the keys are skipped.
    """
    steps: list[float] = []
    labels: list[str] = []
    last = None
    for row in history:
        if step_key not in row or stage_key not in row:
            continue
        number = float(row[stage_key])
        if last is None or number != last:
            steps.append(float(row[step_key]))
            labels.append(f"stage {number:g}")
            last = number
    return steps, labels


def plot_stage_markers(ax, steps: Sequence[float], labels: Sequence[str], color: str = "0.5", **line_kw) -> None:
    """Dashed vertical lines at ``steps`` on a matplotlib ``ax`` with ``labels`` written along
    them near the top (x in data units, y in axes units)."""
    if len(steps) != len(labels):
        raise ValueError(f"{len(steps)} steps but {len(labels)} labels")
    kw = {"linestyle": "--", "linewidth": 0.8, **line_kw}
    for x, text in zip(steps, labels):
        ax.axvline(x, color=color, **kw)
        ax.text(x, 0.98, f" {text}", transform=ax.get_xaxis_transform(), rotation=90,
                va="top", ha="left", fontsize="small", color=color)
