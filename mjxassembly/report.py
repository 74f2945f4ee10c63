"""Logging sinks and training plots.

Sinks are callables ``sink(step, metrics)`` that the CLIs attach to a learner's ``progress_fn``
(the learners never import a logging backend): `CSVSink`, `TensorBoardSink`, `ProgressBar`, and
`fan_out` to call several. `plot_sac_training` draws the thesis's training figures from the CSV:
success rate per 100 episodes (Figs. 26-29, 35), mean episode reward (Figs. 30, 32-33), and actor
and critic loss (Figs. 31, 34), against episodes, as PNGs.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

Sink = Callable[[int, Mapping[str, float]], None]


def fan_out(*sinks: Sink | None) -> Sink:
    """One ``progress_fn`` calling every given sink in order (None entries are skipped)."""
    active = [s for s in sinks if s is not None]

    def call(step: int, metrics: Mapping[str, float]) -> None:
        for sink in active:
            sink(step, metrics)

    return call


class CSVSink:
    """Appends one row per call to ``path`` (column ``step`` plus every metric seen so far).

    A metric that first appears later (e.g. evaluation results) widens the header; the file
    is then rewritten once with the new columns, earlier rows left blank there.

    An existing file is continued (a resumed run keeps its history). ``keep_until``: the step
    the run resumes from; rows logged after it (the stretch between the last checkpoint and the
    stop, which the resumed run trains again) are dropped, so every step appears once.
    """

    def __init__(self, path: str | Path, keep_until: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._columns: list[str] = ["step"]
        self._rows: list[dict] = []
        if self.path.exists():
            with open(self.path, newline="") as f:
                reader = csv.DictReader(f)
                self._columns = list(reader.fieldnames or ["step"])
                self._rows = list(reader)
            if keep_until is not None:
                kept = [r for r in self._rows if float(r["step"]) <= keep_until]
                if len(kept) < len(self._rows):
                    self._rows = kept
                    self._rewrite()

    def _rewrite(self) -> None:
        with open(self.path, "w", newline="") as f:
            writer = csv.DictWriter(f, self._columns)
            writer.writeheader()
            writer.writerows(self._rows)

    def __call__(self, step: int, metrics: Mapping[str, float]) -> None:
        row = {"step": int(step), **{k: float(v) for k, v in metrics.items()}}
        self._rows.append(row)
        new = [k for k in row if k not in self._columns]
        if new or not self.path.exists():
            self._columns += new
            self._rewrite()
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self._columns).writerow(row)


class TensorBoardSink:
    """Writes every metric as a TensorBoard scalar (tensorboardX, imported on first use).

    ``keep_until``: as for `CSVSink`; TensorBoard hides the earlier events logged after it
    (a purge event at the next step)."""

    def __init__(self, log_dir: str | Path, keep_until: int | None = None):
        from tensorboardX import SummaryWriter

        purge = None if keep_until is None else int(keep_until) + 1
        self._writer = SummaryWriter(str(log_dir), purge_step=purge)

    def __call__(self, step: int, metrics: Mapping[str, float]) -> None:
        for name, value in metrics.items():
            if math.isfinite(float(value)):
                self._writer.add_scalar(name, float(value), int(step))
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class ProgressBar:
    """A tqdm bar over env steps showing steps/s, success rate, return and learning rate."""

    FIELDS = (
        ("steps_per_second", "steps/s", "{:.0f}"),
        ("training/success_rate", "success", "{:.2f}"),
        ("training/episode_reward", "return", "{:.1f}"),
        ("eval/episode_reward", "eval", "{:.1f}"),
        ("training/learning_rate", "lr", "{:.1e}"),
    )

    def __init__(self, total: int, initial: int = 0, **tqdm_kwargs):
        from tqdm import tqdm

        self._bar = tqdm(
            total=total, initial=initial, unit="step", dynamic_ncols=True, **tqdm_kwargs
        )
        self._last = initial

    def __call__(self, step: int, metrics: Mapping[str, float]) -> None:
        self._bar.update(int(step) - self._last)
        self._last = int(step)
        shown = {
            label: fmt.format(metrics[key]) for key, label, fmt in self.FIELDS if key in metrics
        }
        self._bar.set_postfix(shown, refresh=True)

    def close(self) -> None:
        self._bar.close()


def read_csv(path: str | Path) -> dict[str, list[float]]:
    """Columns of a `CSVSink` file as float lists (blank cells become NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns = rows[0].keys() if rows else []
    cell = lambda r, c: float(r[c]) if r.get(c) not in (None, "") else math.nan  # noqa: E731
    return {c: [cell(r, c) for r in rows] for c in columns}


def success_axis(ax, xlabel: str | None, ylabel: str, title: str | None = None,
                 grid: bool = True) -> None:
    """Dress a matplotlib axis of success rates: the labels (``xlabel`` None: left to a shared
    axis), y from just below 0 to just above 1, the title if any and a light grid."""
    if xlabel is not None:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(-0.02, 1.02)
    if title is not None:
        ax.set_title(title)
    if grid:
        ax.grid(alpha=0.3)


def _plot(ax, series: Iterable["Series"], xlabel: str, ylabel: str):
    for ser in series:
        points = [(a, b) for a, b in zip(ser.x, ser.y) if math.isfinite(a) and math.isfinite(b)]
        if points:
            ax.plot(*zip(*points), ser.style, label=ser.label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()


@dataclasses.dataclass(frozen=True)
class Series:
    """One line of a figure: ``x``, ``y`` (NaN where the row has no value), its legend label
    and matplotlib format string (evaluations, logged only every ``eval_interval`` steps, get
    markers so that a single evaluation is visible too)."""

    label: str
    x: Sequence[float]
    y: Sequence[float]
    style: str = "-"


@dataclasses.dataclass(frozen=True)
class Figure:
    """One PNG of `plot_sac_training`: file name, title, y label, lines, and the curriculum
    stage changes as ``(x positions, labels)`` (drawn as dashed vertical lines)."""

    name: str
    title: str
    ylabel: str
    series: tuple[Series, ...]
    stages: tuple[tuple[float, ...], tuple[str, ...]] = ((), ())


def sac_training_figures(data: Mapping[str, Sequence[float]]) -> tuple[str, list[Figure]]:
    """The figures of `plot_sac_training` for a CSV read back by `read_csv`, without drawing:
    ``(x label, figures)``.

    The x axis is finished episodes (env steps if none has finished yet). Training curves are
    over the last 100 episodes (``training/*``); the deterministic evaluations (``eval/*``, one
    row per evaluation) are drawn with markers; stage changes come from the logged
    ``curriculum/stage_number`` (`mjxassembly.curriculum.stage_change_markers`).
    """
    episodes = list(data.get("training/episodes", []))
    if episodes and any(e > 0 for e in episodes if math.isfinite(e)):
        x_key, xlabel = "training/episodes", "episodes"
    else:
        x_key, xlabel = "step", "env steps"
    x = list(data.get(x_key, []))
    stages: tuple[tuple[float, ...], tuple[str, ...]] = ((), ())
    if "curriculum/stage_number" in data:
        from mjxassembly.curriculum import stage_change_markers

        rows = [
            {"x": a, "stage": b} for a, b in zip(x, data["curriculum/stage_number"])
            if math.isfinite(a) and math.isfinite(b)
        ]
        steps, labels = stage_change_markers(rows, step_key="x", stage_key="stage")
        stages = (tuple(steps[1:]), tuple(labels[1:]))  # the first row is the start, not a change

    def series(key: str, label: str, style: str = "-") -> list[Series]:
        return [Series(label, x, list(data[key]), style)] if key in data else []

    figures = []
    if "training/success_rate" in data or "eval/success_rate" in data:
        figures.append(Figure(
            "success_rate.png", "Success rate per 100 episodes", "success rate",
            tuple(series("training/success_rate", "training (last 100 episodes)")
                  + series("eval/success_rate", "evaluation (deterministic)", "o-")),
            stages,
        ))
    figures.append(Figure(
        "mean_reward.png", "Mean reward", "episode return",
        tuple(series("training/episode_reward", "training (last 100 episodes)")
              + series("eval/episode_reward", "evaluation (deterministic)", "o-")),
        stages,
    ))
    figures.append(Figure(
        "loss.png", "Actor and critic loss", "loss",
        tuple(series("training/actor_loss", "actor loss")
              + series("training/critic_loss", "critic loss")),
        stages,
    ))
    return xlabel, figures


def plot_sac_training(csv_path: str | Path, out_dir: str | Path, title: str = "") -> list[Path]:
    """PNG figures of a SAC run from its CSV log, like the thesis's Figs. 26-35.

    Writes ``success_rate.png`` (success rate over the last 100 episodes and of the
    evaluations, if the env reports success), ``mean_reward.png`` (mean return of the last 100
    episodes and the evaluation return) and ``loss.png`` (actor and critic loss), against
    finished episodes (env steps if no episode has finished), with the curriculum's stage
    changes marked (see `sac_training_figures`). Returns the written paths.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly.curriculum import plot_stage_markers

    xlabel, figures = sac_training_figures(read_csv(csv_path))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for spec in figures:
        fig, ax = plt.subplots(figsize=(7, 4))
        _plot(ax, spec.series, xlabel, spec.ylabel)
        plot_stage_markers(ax, *spec.stages)
        ax.set_title(f"{title}: {spec.title}" if title else spec.title)
        fig.tight_layout()
        fig.savefig(out_dir / spec.name, dpi=120)
        plt.close(fig)
        written.append(out_dir / spec.name)
    return written
