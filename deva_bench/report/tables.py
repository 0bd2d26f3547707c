"""Build the report's tables from a run's episodes: the DeVA paper layouts plus per-suite/per-task."""
from __future__ import annotations

from dataclasses import dataclass, field

from deva_bench.report import layout as L
from deva_bench.report.reference import RefRow
from deva_bench.report.table import Cell, Row, Table, average_cell
from deva_bench.scoring.summary import group_by, summarize
from deva_bench.types import EpisodeResult


@dataclass
class RunView:
    """A run's episodes with its resolved protocols (from the manifest), ready to tabulate."""

    run_id: str
    label: str
    results: list[EpisodeResult]
    protocols: dict[str, dict] = field(default_factory=dict)
    caps: dict[str, int] = field(default_factory=dict)  # step cap actually used, per suite

    @classmethod
    def from_run(cls, manifest: dict, results: list[EpisodeResult]) -> "RunView":
        policy = manifest.get("policy") or {}
        label = policy.get("name") or policy.get("adapter") or manifest.get("run_id", "run")
        protocols = {s["name"]: s for s in manifest.get("suites") or [] if isinstance(s, dict) and "name" in s}
        override = (manifest.get("config") or {}).get("max_steps")
        env_proto = manifest.get("env_protocol") or {}
        caps = {}
        for name, p in protocols.items():
            used = (env_proto.get(name) or {}).get("max_steps") or override or p.get("max_steps")
            if used:
                caps[name] = int(used)
        return cls(run_id=str(manifest.get("run_id", "")), label=str(label), results=results,
                   protocols=protocols, caps=caps)

    def cap_overrides(self) -> dict[str, tuple[int, int]]:
        """Suites whose step cap differs from the declared protocol: {suite: (declared, used)}."""
        out = {}
        for s, used in self.caps.items():
            declared = self.protocol(s).get("max_steps")
            if declared and int(declared) != used and s in self.suites:
                out[s] = (int(declared), used)
        return out

    @property
    def suites(self) -> list[str]:
        order = list(self.protocols)
        present = {r.key.suite for r in self.results}
        return [s for s in order if s in present] + sorted(present - set(order))

    def control(self, suite: str) -> list[EpisodeResult]:
        return [r for r in self.results if r.key.suite == suite and L.is_control(r)]

    def protocol(self, suite: str) -> dict:
        return self.protocols.get(suite, {})


def _ref_rows(refs: list[RefRow], key: str, columns: list[str]) -> list[Row]:
    return [Row(r.method, [Cell(text=r.text[c]) if c in r.text else Cell.reference(r.values.get(c))
                           for c in columns], source=r.source)
            for r in refs if r.table == key]


def _ref_text_columns(refs: list[RefRow], key: str) -> list[str]:
    """Non-numeric columns the reference rows of ``key`` carry (e.g. RoboCasa's demos per task)."""
    return sorted({c for r in refs if r.table == key for c in r.text})


def _unfilled_note(refs: list[RefRow], key: str) -> list[str]:
    empty = [r for r in refs if r.table == key and all(v is None for v in r.values.values())]
    if not empty:
        return []
    return [f"Reference rows without numbers ({', '.join(sorted({r.file for r in empty}))}): "
            f"{'; '.join(sorted({r.source for r in empty}))}."]


CELL_NOTE = ("Cells: success % ± std over seeds [95% Wilson interval]; episodes with an error are "
             "excluded from rates and listed apart.")


def libero_table(view: RunView, refs: list[RefRow]) -> Table | None:
    """Spatial, Object, Goal, Long, Short-Avg, Avg (+ LIBERO-90 when run), control episodes only."""
    stats = {s: summarize(view.control(s)) for s, _ in L.LIBERO_COLUMNS + L.EXTRA_LIBERO}
    if not any(st.n or st.n_errors for st in stats.values()):
        return None
    columns = [lab for _, lab in L.LIBERO_COLUMNS] + ["Short-Avg", "Avg"]
    cells = [Cell.success(stats[s]) if stats[s].n else Cell() for s, _ in L.LIBERO_COLUMNS]
    have = {s for s, _ in L.LIBERO_COLUMNS if stats[s].n}
    short = average_cell([stats[s] for s in L.SHORT]) if set(L.SHORT) <= have else Cell()
    avg = average_cell([stats[s] for s, _ in L.LIBERO_COLUMNS]) if len(have) == 4 else Cell()
    cells += [short, avg]
    for s, lab in L.EXTRA_LIBERO:
        if stats[s].n:
            columns.append(lab)
            cells.append(Cell.success(stats[s]))
    notes = [CELL_NOTE, "Short-Avg = mean of Spatial/Object/Goal; Avg = mean of the four suites "
             "(shown only when all are in the run)."]
    for s, (declared, used) in view.cap_overrides().items():
        notes.append(f"WARNING: {s} ran with a step cap of {used} instead of the protocol's {declared}: "
                     "not comparable to published numbers.")
    missing = [lab for s, lab in L.LIBERO_COLUMNS if s not in have]
    if missing:
        notes.append(f"Not in this run: {', '.join(missing)}.")
    t = Table("libero", "LIBERO success rate (%)", columns,
              [Row(view.label, cells), *_ref_rows(refs, "libero", columns)], notes)
    t.notes += _unfilled_note(refs, "libero")
    return t


def perturbed(view: RunView) -> list[EpisodeResult]:
    return [r for r in view.results if L.perturbation_of(r) is not None]


def axes_present(view: RunView) -> list[str]:
    seen = {L.perturbation_of(r)[0] for r in perturbed(view)}
    known = [a for a in L.AXES if a in seen]
    return known + sorted(seen - set(known))


def liberoplus_tables(view: RunView, refs: list[RefRow]) -> list[Table]:
    """Per-axis success + Total over all perturbed episodes; and success per axis and level.

    Any suite's perturbed episodes (LIBERO, Meta-World, yam, ...): one row for the run and, when
    the episodes come from several suites or sources, one row per suite and source (official
    LIBERO-Plus variants vs deva-bench's own axes). Published LIBERO-Plus rows only beside LIBERO."""
    pert = perturbed(view)
    if not pert:
        return []
    suites = sorted({r.key.suite for r in pert})
    libero = any(L.is_libero_family(s, view.protocol(s)) for s in suites)
    axes = axes_present(view)
    columns = [L.axis_label(a) for a in L.AXES] + [L.axis_label(a) for a in axes if a not in L.AXES]
    groups = group_by(pert, lambda r: (r.key.suite, L.variant_source(r)))

    def row(label, eps, control_suites):
        by_axis = group_by(eps, lambda r: L.perturbation_of(r)[0])
        cells = []
        for col in columns:
            axis = next((a for a in axes if L.axis_label(a) == col), None)
            cells.append(Cell.success(summarize(by_axis[axis])) if axis in by_axis else Cell())
        control = [r for r in view.results if L.perturbation_of(r) is None and r.key.suite in control_suites]
        cells += [Cell.success(summarize(eps)), Cell.success(summarize(control)) if control else Cell()]
        return Row(label, cells)

    rows = [row(view.label, pert, suites)]
    if len(groups) > 1:
        rows += [row(f"{s}: {src}", groups[(s, src)], [s]) for s, src in sorted(groups)]
    columns = columns + ["Total", "Control"]
    title = "LIBERO-Plus success rate per perturbation axis (%)" if libero else \
        "Success rate per perturbation axis (%) (LIBERO-Plus-style axes)"
    main = Table("libero_plus", title, columns, [*rows, *(_ref_rows(refs, "libero_plus", columns) if libero else [])],
                 [CELL_NOTE, f"Perturbed episodes from: {', '.join(suites)}. Total = all perturbed "
                  "episodes; Control = the same suites unperturbed (variant \"\")."])
    sources = variant_sources_note(groups)
    main.notes.append(sources)
    if libero:
        main.notes += _unfilled_note(refs, "libero_plus")
    levels = sorted({L.perturbation_of(r)[1] for r in pert}, key=lambda x: (str(type(x)), x))
    lcols = [f"L{lv}" if lv is not None else "any" for lv in levels]
    per_suite = len(suites) > 1
    lrows = []
    for s in (suites if per_suite else [None]):
        eps = [r for r in pert if s is None or r.key.suite == s]
        by_axis = group_by(eps, lambda r: L.perturbation_of(r)[0])
        for a in axes:
            if a not in by_axis:
                continue
            by_level = group_by(by_axis[a], lambda r: L.perturbation_of(r)[1])
            label = L.axis_label(a) if s is None else f"{s}: {L.axis_label(a)}"
            lrows.append(Row(label, [Cell.success(summarize(by_level[lv])) if lv in by_level else Cell()
                                     for lv in levels]))
    ltitle = ("LIBERO-Plus success rate" if libero else "Success rate") + " per axis and level (%)"
    lvl = Table("libero_plus_levels", ltitle, lcols, lrows, [CELL_NOTE, sources],
                label_header="Axis")
    return [main, lvl]


def variant_sources_note(groups: dict) -> str:
    """Which perturbed episodes are official LIBERO-Plus variants and which deva-bench's own."""
    parts = []
    for src, what in L.VARIANT_SOURCES.items():
        have = sorted((s, len(eps)) for (s, g), eps in groups.items() if g == src)
        if have:
            parts.append(f"{what}: " + ", ".join(f"{s} ({n} episodes)" for s, n in have))
    return "Variants: " + "; ".join(parts) + "."


def robocasa_tables(view: RunView, refs: list[RefRow]) -> list[Table]:
    """Average over the (24) RoboCasa tasks, and per task."""
    suites = [s for s in view.suites if L.is_robocasa(s, view.protocol(s))]
    if not suites:
        return []
    eps = [r for s in suites for r in view.control(s)]
    tasks = group_by(eps, lambda r: (r.key.suite, r.key.task))
    stats = {k: summarize(v) for k, v in tasks.items()}
    n_tasks = sum(1 for s in stats.values() if s.n)
    extra = _ref_text_columns(refs, "robocasa")  # "Demos / task" of the published rows
    columns = [*extra, "Average"]
    main = Table("robocasa", "RoboCasa success rate (%)", columns,
                 [Row(view.label, [*(Cell() for _ in extra), average_cell(list(stats.values()))]),
                  *_ref_rows(refs, "robocasa", columns)],
                 [CELL_NOTE, f"Average = mean of per-task success over {n_tasks} of {L.ROBOCASA_TASKS} tasks."])
    main.notes += _unfilled_note(refs, "robocasa")
    rows = [Row(L.task_name(view.protocol(s), t), [Cell.success(st)]) for (s, t), st in stats.items()]
    per = Table("robocasa_tasks", "RoboCasa success per task (%)", ["Success"], rows, [CELL_NOTE],
                label_header="Task")
    return [main, per]


def stage_distribution(results: list[EpisodeResult]) -> str:
    """``"1×7, 0.5×2, 0×1"``: how many evaluated episodes ended at each credit (highest first)."""
    counts: dict[float, int] = {}
    for r in results:
        if r.error is None and r.score is not None:
            counts[float(r.score)] = counts.get(float(r.score), 0) + 1
    return ", ".join(f"{c:g}×{n}" for c, n in sorted(counts.items(), reverse=True)) or "–"


def partial_credit_table(view: RunView, refs: list[RefRow]) -> Table | None:
    """YAM-style: mean partial credit per task with a bootstrap interval, plus success."""
    scored = [r for r in view.results if r.score is not None and L.is_control(r)]
    if not scored:
        return None
    suites = sorted({r.key.suite for r in scored})
    eps = [r for s in suites for r in view.control(s)]
    groups = group_by(eps, lambda r: (r.key.suite, r.key.task))
    rows, all_stats = [], []
    for (s, t), rs in groups.items():
        st = summarize(rs)
        all_stats.append(st)
        name = L.task_name(view.protocol(s), t)
        rows.append(Row(name if len(suites) == 1 else f"{s} {name}",
                        [Cell.score(st), Cell.success(st), Cell(text=stage_distribution(rs))]))
    overall = summarize(eps)
    rows.append(Row("Average", [Cell.score(overall), Cell.success(overall), Cell(text=stage_distribution(eps))]))
    cols = ["Partial credit", "Success", "Stages reached"]
    t = Table("partial_credit", f"Partial credit per task (%) — {', '.join(suites)}",
              cols, rows + _ref_rows(refs, "partial_credit", cols),
              ["Partial credit: mean score ± std over seeds [95% bootstrap interval]; Success: "
               "[95% Wilson interval]; Stages reached: episodes per credit of the most advanced stage "
               "(credit×count)."], label_header="Task")
    t.notes += _unfilled_note(refs, "partial_credit")
    return t


def yam_table(view: RunView, refs: list[RefRow]) -> Table | None:
    """The paper's real-world layout: one column per YAM task + Average; the run's partial credit
    and success rows, then the published rows (``yam`` reference table)."""
    suites = [s for s in view.suites if L.is_yam(s, view.protocol(s))]
    if not suites:
        return None
    by_column: dict[str, list[EpisodeResult]] = {}
    for s in suites:
        for r in view.control(s):
            col = L.yam_column(view.protocol(s), r.key.task)
            if col:
                by_column.setdefault(col, []).append(r)
    if not by_column:
        return None
    columns = [lab for _, lab in L.YAM_COLUMNS] + ["Average"]
    stats = {c: summarize(rs) for c, rs in by_column.items()}
    have = [stats[lab] for _, lab in L.YAM_COLUMNS if lab in stats]
    credit = [Cell.score(stats[c]) if c in stats else Cell() for c in columns[:-1]]
    means = [st.score_mean for st in have if st.score_mean is not None]
    credit.append(Cell(value=100 * sum(means) / len(means)) if len(means) == len(L.YAM_COLUMNS) else Cell())
    success = [Cell.success(stats[c]) if c in stats else Cell() for c in columns[:-1]]
    success.append(average_cell(have) if len(have) == len(L.YAM_COLUMNS) else Cell())
    rows = [Row(f"{view.label} (partial credit)", credit), Row(f"{view.label} (success)", success),
            *_ref_rows(refs, "yam", columns)]
    notes = [CELL_NOTE, "Average = equal-weight mean over the three tasks (shown only when all are in the run).",
             f"This run: the simulated suite ({', '.join(suites)}). Published rows (if any): the paper's real "
             "I2RT YAM robot, 10 trials per task; the paper calls them success rates."]
    return Table("yam", "YAM bimanual tasks, paper layout (%)", columns, rows, notes)


def suites_table(view: RunView) -> Table:
    """Every suite of the run (control episodes): success, episodes, errors, mean steps to success."""
    rows = []
    any_goal = False
    for s in view.suites:
        st = summarize(view.control(s))
        succ = [r.steps for r in view.control(s) if r.error is None and r.success]
        goal = [float(r.extra["goal_credit"]) for r in view.control(s)
                if r.error is None and "goal_credit" in (r.extra or {})]
        any_goal = any_goal or bool(goal)
        rows.append(Row(f"{L.suite_label(s, view.protocol(s))} ({s})",
                        [Cell.success(st), Cell(text=str(st.n)), Cell(text=str(st.n_errors)),
                         Cell(text=f"{sum(succ) / len(succ):.0f}" if succ else "–"),
                         Cell(text=f"{100 * sum(goal) / len(goal):.1f}" if goal else "–")]))
    columns = ["Success", "Episodes", "Errors", "Steps to success", "Goal credit"]
    notes = [CELL_NOTE]
    if any_goal:
        notes.append("Goal credit (LIBERO bonus metric): mean % of the task's BDDL goal predicates "
                     "that held at the best moment of the episode (100 for a success).")
    else:
        columns = columns[:-1]
        rows = [Row(r.label, r.cells[:-1], source=r.source) for r in rows]
    return Table("suites", f"Per suite — {view.label}", columns, rows, notes, label_header="Suite")


def task_table(view: RunView, suite: str) -> Table:
    rows = []
    for t, rs in group_by(view.control(suite), lambda r: r.key.task).items():
        st = summarize(rs)
        rows.append(Row(L.task_name(view.protocol(suite), t), [Cell.success(st), Cell(text=str(st.n)),
                                                                Cell(text=str(st.n_errors))]))
    return Table(f"tasks_{suite}", f"{suite}: success per task (%)", ["Success", "Episodes", "Errors"], rows,
                 label_header="Task")


def main_tables(view: RunView, refs: list[RefRow]) -> list[Table]:
    """The paper-layout tables that apply to this run (LIBERO, LIBERO-Plus, RoboCasa, partial credit, YAM)."""
    out: list[Table] = []
    t = libero_table(view, refs)
    if t:
        out.append(t)
    out += liberoplus_tables(view, refs)
    out += robocasa_tables(view, refs)
    t = partial_credit_table(view, refs)
    if t:
        out.append(t)
    t = yam_table(view, refs)
    if t:
        out.append(t)
    return out
