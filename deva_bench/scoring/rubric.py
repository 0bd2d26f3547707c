"""Stage-wise partial credit (YAM-style rubrics) as data, scored from a per-step predicate trace.

A rubric is an ordered list of stages, each with a credit in [0, 1] (strictly increasing) and a
condition on predicates. A condition is ``when: [lit, ...]`` (all must hold at one step) or
``any_of: [[lit, ...], ...]`` (one of several conjunctions). A literal is ``pred``, ``not pred`` or
``ever pred`` (pred held at this step or any earlier one).

Score = credit of the most advanced stage completed during the episode; 0 when none was. A stage,
once completed, stays completed (losing the grasp later does not take credit away). With
``order: ladder`` (the default) a stage counts only at a step at which every earlier stage has
already counted (at that step or before): a stage reached "out of order" is not credited until its
predecessors are. ``order: max`` credits any stage whose condition ever held.

Pure Python: no simulator, no numpy needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from deva_bench.errors import UsageError, suggest

ORDERS = ("ladder", "max")
RUBRIC_KEYS = ("rubric", "task", "order", "description", "stages")


@dataclass(frozen=True)
class Literal:
    pred: str
    negate: bool = False
    ever: bool = False

    def text(self) -> str:
        return ("not " if self.negate else "ever " if self.ever else "") + self.pred


@dataclass(frozen=True)
class Stage:
    name: str
    credit: float
    clauses: tuple[tuple[Literal, ...], ...]  # disjunction of conjunctions
    description: str = ""
    line: int = 0


@dataclass(frozen=True)
class Rubric:
    name: str
    stages: tuple[Stage, ...]
    order: str = "ladder"
    task: str = ""
    description: str = ""
    source: str = ""

    @property
    def predicates(self) -> frozenset[str]:
        return frozenset(lit.pred for s in self.stages for c in s.clauses for lit in c)

    @property
    def stage_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.stages)

    def credit_of(self, stage: str | None) -> float:
        """Credit of a named stage (None → 0)."""
        if stage is None:
            return 0.0
        for s in self.stages:
            if s.name == stage:
                return s.credit
        raise UsageError(f"rubric {self.name}: unknown stage {stage!r}.{suggest(stage, self.stage_names)} "
                         f"Valid: {', '.join(self.stage_names)}")


@dataclass
class RubricScore:
    score: float = 0.0
    stage: str | None = None              # most advanced stage completed so far
    reached: dict[str, int] = field(default_factory=dict)  # stage -> first step it counted

    def to_dict(self) -> dict[str, Any]:
        return {"score": self.score, "stage": self.stage, "reached": dict(self.reached)}


# -- loading -------------------------------------------------------------------------------------
class _LineLoader(yaml.SafeLoader):
    """SafeLoader that records each mapping's 1-based line under ``__line__``."""


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> dict:
    mapping = loader.construct_mapping(node, deep=True)
    mapping["__line__"] = node.start_mark.line + 1
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _parse_literal(text: Any, where: str, known: frozenset[str] | None) -> Literal:
    if not isinstance(text, str) or not text.split():
        raise UsageError(f"{where}: a literal must be 'pred', 'not pred' or 'ever pred', got {text!r}")
    words = text.split()
    if len(words) == 2 and words[0] in ("not", "ever"):
        lit = Literal(words[1], negate=words[0] == "not", ever=words[0] == "ever")
    elif len(words) == 1:
        lit = Literal(words[0])
    else:
        raise UsageError(f"{where}: bad literal {text!r}: expected 'pred', 'not pred' or 'ever pred'")
    if known is not None and lit.pred not in known:
        raise UsageError(f"{where}: unknown predicate {lit.pred!r}.{suggest(lit.pred, known)} "
                         f"Valid: {', '.join(sorted(known))}")
    return lit


def _parse_stage(raw: Any, index: int, source: str, known: frozenset[str] | None) -> Stage:
    if not isinstance(raw, dict):
        raise UsageError(f"{source}: stage {index + 1} must be a mapping with name, credit, when/any_of")
    line = int(raw.get("__line__", 0))
    where = f"{source}:{line}"
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise UsageError(f"{where}: stage {index + 1} needs a 'name'")
    credit = raw.get("credit")
    if isinstance(credit, bool) or not isinstance(credit, (int, float)):
        raise UsageError(f"{where}: stage {name!r} needs a numeric 'credit' in [0, 1], got {credit!r}")
    if not 0.0 <= float(credit) <= 1.0:
        raise UsageError(f"{where}: stage {name!r} has credit {credit} outside [0, 1]")
    unknown = sorted(str(k) for k in set(raw) - {"name", "credit", "when", "any_of", "description", "__line__"})
    if unknown:
        raise UsageError(f"{where}: stage {name!r} has unknown key(s) {unknown}; "
                         "valid: name, credit, when, any_of, description")
    if ("when" in raw) == ("any_of" in raw):
        raise UsageError(f"{where}: stage {name!r} needs exactly one of 'when' or 'any_of'")
    groups = [raw["when"]] if "when" in raw else raw["any_of"]
    if not isinstance(groups, list) or not groups or not all(isinstance(g, list) and g for g in groups):
        raise UsageError(f"{where}: stage {name!r}: 'when' is a non-empty list of literals, "
                         "'any_of' a non-empty list of such lists")
    clauses = tuple(tuple(_parse_literal(t, where, known) for t in g) for g in groups)
    return Stage(name, float(credit), clauses, str(raw.get("description", "")), line)


def parse_rubric(doc: Mapping[str, Any], source: str = "<rubric>",
                 known_predicates: Iterable[str] | None = None) -> Rubric:
    """Validate a rubric mapping (as loaded from YAML); errors name the file and line."""
    known = frozenset(known_predicates) if known_predicates is not None else None
    if not isinstance(doc, Mapping) or not isinstance(doc.get("stages"), list) or not doc["stages"]:
        raise UsageError(f"{source}: a rubric needs a non-empty 'stages' list")
    unknown = sorted(str(k) for k in set(doc) - {*RUBRIC_KEYS, "__line__"})
    if unknown:
        raise UsageError(f"{source}: unknown rubric key(s) {unknown}; valid: {', '.join(RUBRIC_KEYS)}")
    order = str(doc.get("order", "ladder"))
    if order not in ORDERS:
        raise UsageError(f"{source}:{doc.get('__line__', 1)}: unknown order {order!r}; valid: {', '.join(ORDERS)}")
    stages = [_parse_stage(raw, i, source, known) for i, raw in enumerate(doc["stages"])]
    for prev, cur in zip(stages, stages[1:]):
        if cur.credit <= prev.credit:
            raise UsageError(f"{source}:{cur.line}: credits must increase: stage {cur.name!r} has "
                             f"{cur.credit} after {prev.name!r} with {prev.credit}")
    names = [s.name for s in stages]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise UsageError(f"{source}: stage name {dup!r} is used twice")
    return Rubric(name=str(doc.get("rubric", Path(source).stem)), stages=tuple(stages), order=order,
                  task=str(doc.get("task", "")), description=str(doc.get("description", "")), source=source)


def load_rubric(path: str | Path, known_predicates: Iterable[str] | None = None) -> Rubric:
    """Read and validate a rubric YAML file (``yaml`` safe loading, no code tags)."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"no rubric file {path}")
    try:
        doc = yaml.load(path.read_text(encoding="utf-8"), Loader=_LineLoader)  # noqa: S506 - a SafeLoader subclass
    except UnicodeDecodeError as e:
        raise UsageError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except yaml.YAMLError as e:
        raise UsageError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    return parse_rubric(doc or {}, source=str(path), known_predicates=known_predicates)


# -- scoring -------------------------------------------------------------------------------------
class RubricProgress:
    """Incremental scorer: feed one step's predicate values at a time (what an env does)."""

    def __init__(self, rubric: Rubric):
        self.rubric = rubric
        self._needed = rubric.predicates
        self.reset()

    def reset(self) -> None:
        self.t = -1
        self._ever: set[str] = set()
        self._done = [False] * len(self.rubric.stages)
        self.result = RubricScore()

    def _holds(self, lit: Literal, values: Mapping[str, Any]) -> bool:
        if lit.ever:
            return lit.pred in self._ever
        v = bool(values[lit.pred])
        return not v if lit.negate else v

    def update(self, values: Mapping[str, Any]) -> RubricScore:
        """Add one step; returns the score so far (never decreases)."""
        missing = self._needed - set(values)
        if missing:
            raise UsageError(f"rubric {self.rubric.name}: step lacks predicate(s) {sorted(missing)}")
        self.t += 1
        self._ever.update(p for p in self._needed if values[p])
        for i, stage in enumerate(self.rubric.stages):
            if self._done[i]:
                continue
            if self.rubric.order == "ladder" and not all(self._done[:i]):
                break
            if any(all(self._holds(lit, values) for lit in clause) for clause in stage.clauses):
                self._done[i] = True
                self.result.reached[stage.name] = self.t
                if stage.credit >= self.result.score:
                    self.result.score, self.result.stage = stage.credit, stage.name
        return self.result


def score_trace(rubric: Rubric, trace: Sequence[Mapping[str, Any]]) -> RubricScore:
    """Score a whole episode from its per-step predicate values (empty trace → 0)."""
    progress = RubricProgress(rubric)
    for values in trace:
        progress.update(values)
    return progress.result


def score_observed(rubric: Rubric, observed: Iterable[str]) -> float:
    """Score a trial annotated by a person with the stage names they saw (most advanced counts).

    Unknown stage names raise a UsageError naming the valid ones.
    """
    best = 0.0
    for name in observed:
        best = max(best, rubric.credit_of(name))
    return best
