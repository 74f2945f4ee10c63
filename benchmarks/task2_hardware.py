"""Task 2 per hardware (issue 5 exp. 5): success of the hinge track, operator and ramp episodes
against env steps, from the ``metrics.csv`` of ``train.py --task task2`` runs.

The curriculum logs cumulative episode and success counts per hardware
(``curriculum/episodes/<hw>``, ``curriculum/successes/<hw>``, replays included); this script
turns them into the success rate of the episodes that ended within each logged chunk (so a
rate is not diluted by the window's older episodes), with the curriculum stage as a second
panel and the chunks in which new-task exploration ran (``curriculum/exploring`` > 0) shaded.

    python train.py --task task2 --steps 1000000 --run-dir runs/task2
    python benchmarks/task2_hardware.py runs/task2/metrics.csv --out runs/task2/task2_hardware.png
    python benchmarks/task2_hardware.py A/metrics.csv B/metrics.csv --labels before after --out fig.png

Several CSVs (e.g. a run and its resumed copy with a change) are drawn in one figure, one line
style each. Prints, per CSV and hardware, the episodes and successes of the last ``--last``
chunks.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

HARDWARE = ("hinge_track", "operator", "ramp")


def chunk_counts(rows: list[dict], hw: str) -> tuple[list[float], list[int], list[int]]:
    """``(env steps, episodes, successes)`` of ``hw`` that ended within each logged chunk with
    at least one such episode; the first row counts from zero."""
    steps, episodes, successes = [], [], []
    prev_e = prev_s = 0
    for r in rows:
        e, s = round(float(r[f"curriculum/episodes/{hw}"])), round(float(r[f"curriculum/successes/{hw}"]))
        if e > prev_e:
            steps.append(float(r["step"]))
            episodes.append(e - prev_e)
            successes.append(s - prev_s)
        prev_e, prev_s = e, s
    return steps, episodes, successes


def read(path: str) -> list[dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    need = {"step", "curriculum/stage_number"} | {f"curriculum/{k}/{hw}" for k in ("episodes", "successes")
                                                  for hw in HARDWARE}
    if not rows or not need <= set(rows[0]):
        missing = sorted(need - set(rows[0])) if rows else ["(no rows)"]
        raise SystemExit(f"{path}: not a train.py --task task2 metrics.csv (missing {missing[:4]})")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", nargs="+", help="metrics.csv of train.py --task task2 runs")
    p.add_argument("--labels", nargs="+", help="one legend label per CSV (default: its folder)")
    p.add_argument("--last", type=int, default=3, help="chunks summed in the printed summary")
    p.add_argument("--out", required=True, help="PNG to write")
    args = p.parse_args(argv)
    labels = args.labels or [Path(c).parent.name for c in args.csv]
    if len(labels) != len(args.csv):
        raise SystemExit("--labels needs one label per CSV")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import report

    fig, (ax, ax_stage) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True,
                                       gridspec_kw={"height_ratios": [3, 1]})
    colours = {"hinge_track": "tab:blue", "operator": "tab:green", "ramp": "tab:red"}
    styles = ["-", "--", ":", "-."]
    for i, (path, label) in enumerate(zip(args.csv, labels)):
        rows = read(path)
        style = styles[i % len(styles)]
        for hw in HARDWARE:
            steps, episodes, successes = chunk_counts(rows, hw)
            if steps:
                ax.plot(steps, [k / n for k, n in zip(successes, episodes)], style, color=colours[hw],
                        label=f"{hw} ({label})")
            n, k = sum(episodes[-args.last:]), sum(successes[-args.last:])
            print(f"{label:16} {hw:12} last {args.last} chunks: {k}/{n} successes"
                  + (f" = {k / n:.2f}" if n else ""))
        x = [float(r["step"]) for r in rows]
        ax_stage.step(x, [float(r["curriculum/stage_number"]) for r in rows], style, where="post",
                      color="black", label=label)
        if "curriculum/exploring" in rows[0]:
            for r, x0 in zip(rows, [0.0] + x[:-1]):
                if float(r["curriculum/exploring"] or 0) > 0:
                    ax.axvspan(x0, float(r["step"]), color="tab:red", alpha=0.08, lw=0)
    report.success_axis(ax, None, "success of the chunk's episodes",
                        "Task 2 per hardware (shaded: the new task explores at random)")
    ax.legend(fontsize=8, ncol=2)
    ax_stage.set_ylabel("stage")
    ax_stage.set_xlabel("env steps")
    ax_stage.grid(alpha=0.3)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
