#!/usr/bin/env python3
"""Fig. 4 regenerated: training return vs environment steps, one panel per task.

    python paper_figs/fig4_returns.py PATHS... [--out docs/figures/fig4_returns.png]
        [--column charts/episodic_return] [--smooth 1] [--no-per-seed] [--by-preset]

PATHS: run directories, sweep directories (``index.json``) or folders of run directories
(``kspin.deep.results.find_runs``); runs of one task with the same setup are pooled into one
arm (``paper_arms`` of ``paper_figs/arms.py``). Per arm: each seed's curve (thin), the mean over
seeds (thick) and a band of ± one std over seeds (ddof = 1), at each logged iteration. The
default column is the mean raw return of the training episodes that ended in an iteration
(``docs/deep.md``, metrics.csv columns), so an iteration in which no episode ended has no
value for that seed; ``--smooth N`` averages each seed over its last N logged iterations
first. ``--by-preset``: each task gets one panel per ``--preset`` of its runs (the arms of
each preset pooled among themselves), so that, say, the campaign's PPO and PPO+H
(``--preset cleanrl``) stand beside the paper-preset stage's. The paper's Fig. 4 compares DDPG, DDPG+PER, DDPG+H, PPO and PPO+H on six MuJoCo tasks.

The plotting helpers here (:func:`collect`, :func:`plot`) are shared with
``fig6_hvalues.py`` and ``fig7_k_ablation.py``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kspin.deep.results import RunRecord, curve_band, find_runs, pooled_curves  # noqa: E402
from kspin.validation import invalid  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # arms, paper_numbers, as a script
from arms import arm_sort_key, paper_arms  # noqa: E402
from paper_numbers import TASKS, paper_task  # noqa: E402
from table2 import CUSTOM, MIXED, pooled_setups, preset_of  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COLUMN = "charts/episodic_return"


@dataclass(frozen=True)
class ArmCurve:
    """One arm of one task: its seeds' curves of a metrics column, pooled over its runs."""

    env: str
    label: str
    config: dict[str, Any]
    steps: np.ndarray  # [T] env steps per seed
    values: np.ndarray  # [S, T], NaN where a seed has no value
    seeds: list[int]
    unfinished: int  # runs of the arm without eval.json
    mixed_setups: bool = False  # pooled from runs of different setups (table2.pooled_setups)
    panel: str = ""  # the panel it is drawn in (by_preset: "<env>, --preset <name>"); "" = env

    @property
    def where(self) -> str:
        return self.panel or self.env


def smooth_trailing(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average of each row of ``values [S, T]`` over ``window`` iterations,
    NaN ignored (NaN where the window holds no value). ``window=1`` returns ``values``."""
    if window <= 1 or values.size == 0:
        return values
    ok = np.isfinite(values)
    c = np.cumsum(np.where(ok, values, 0.0), axis=1)
    n = np.cumsum(ok, axis=1)
    pad = np.zeros((values.shape[0], 1))
    c, n = np.hstack([pad, c]), np.hstack([pad, n])
    idx = np.arange(values.shape[1])
    lo = np.maximum(idx + 1 - window, 0)
    tot, cnt = c[:, idx + 1] - c[:, lo], n[:, idx + 1] - n[:, lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def collect(records: Sequence[RunRecord], column: str, smooth: int = 1,
            select: Callable[[dict[str, Any]], bool] | None = None,
            by_preset: bool = False) -> list[ArmCurve]:
    """The arms of ``records`` (those whose config ``select`` accepts) with their curves of
    ``column``; arms without any metrics row are left out. ``by_preset``: the runs of each
    ``--preset`` (``table2.preset_of``) are pooled into arms among themselves and drawn in
    a panel of their own per task, so that the same arm under two presets stands side by side.

    Raises:
        ValueError: ``"paths: ..."`` when no run is given, ``"column: ..."`` when a run lacks
            the column.
    """
    if not records:
        raise invalid("paths", [], "at least one kspin.deep run directory", got="no runs")
    if isinstance(smooth, bool) or not isinstance(smooth, int) or smooth < 1:
        raise invalid("smooth", smooth, "an int >= 1 (iterations)")
    if by_preset:
        parts: dict[str, list[RunRecord]] = {}
        for rec in records:
            parts.setdefault(preset_name(rec.config), []).append(rec)
        return [replace(a, panel=f"{a.env}, {name}")
                for name, recs in sorted(parts.items())
                for a in collect(recs, column, smooth, select)]
    arms = []
    grouped = paper_arms(records)
    mixed = {(n["env"], n["arm"]) for n in pooled_setups(grouped)}
    for (env, label), recs in grouped.items():
        if select is not None and not select(recs[0].config):
            continue
        steps, values, seeds = pooled_curves(recs, column)
        if steps.size == 0:
            continue
        arms.append(ArmCurve(env=env, label=label, config=recs[0].config, steps=steps,
                             values=smooth_trailing(values, smooth), seeds=seeds,
                             unfinished=sum(not r.finished for r in recs),
                             mixed_setups=(env, label) in mixed))
    return arms


def preset_name(config: dict[str, Any]) -> str:
    """``"--preset paper"``, or for a config of no preset the closest one and the values in
    which it differs (``"cleanrl preset but hidden_sizes=[32, 32]"``; ``table2.preset_of``)."""
    p = preset_of(config)
    if p["name"] != CUSTOM:
        return f"--preset {p['name']}"
    keys = [f"{k}={config.get(k)}" for k in p["differs"]]
    return f"{p['closest']} preset but {', '.join(keys)}"


def _env_order(env: str) -> tuple[int, str]:
    """The paper's task order (Tables 2 and 8), other envs after it by name."""
    task = paper_task(env)
    return (TASKS.index(task) if task is not None else len(TASKS), env)


def _legend_text(label: str, arms: list[ArmCurve]) -> str:
    mine = [a for a in arms if a.label == label]
    ns = sorted({len(a.seeds) for a in mine})
    n = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"
    tail = ", unfinished" if any(a.unfinished for a in mine) else ""
    mixed = sorted({a.env for a in mine if a.mixed_setups}, key=_env_order)
    tail += f", {MIXED} pooled setups on {', '.join(mixed)}" if mixed else ""
    return f"{label} ({n} seed{'s' if ns[-1] != 1 else ''}{tail})"


def plot(arms: list[ArmCurve], out: Path, *, ylabel: str, title: str, per_seed: bool = True,
         styles: dict[str, dict[str, Any]] | None = None,
         order: Callable[[ArmCurve], Any] | None = None) -> Path:
    """One panel per task (env id): per arm the mean over seeds (thick), ± one std band
    (ddof = 1) and, with ``per_seed``, each seed's curve (thin). ``styles[label]`` overrides
    the line style of an arm (e.g. ``{"linestyle": "--", "color": "black"}``). One legend for
    the figure, below the panels. Writes a PNG (150 dpi) and returns ``out``."""
    if not arms:
        raise invalid("paths", [], "runs with metrics rows of the plotted column",
                      got="no run with a metrics row")
    styles = styles or {}
    arms = sorted(arms, key=order or (lambda a: (arm_sort_key(a.config), a.label)))
    first_env = {}
    for a in arms:
        first_env.setdefault(a.where, a.env)
    panels = sorted(first_env, key=lambda w: (_env_order(first_env[w]), w))
    labels = list(dict.fromkeys(a.label for a in arms))
    cmap = plt.get_cmap("tab10")
    colors = {lab: cmap(i % 10) for i, lab in enumerate(x for x in labels if x not in styles)}
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    width = max(5.2 * ncols, 7.5)
    texts = {lab: _legend_text(lab, arms) for lab in labels}
    col_in = 0.058 * max(len(t) for t in texts.values()) + 0.7  # legend column, 8 pt text
    leg_cols = max(1, min(3, len(labels), int(width // col_in)))
    leg_rows = math.ceil(len(labels) / leg_cols)
    top_in, legend_in = 0.42, 0.2 * leg_rows + 0.15
    height = 3.6 * nrows + top_in + legend_in
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False,
                             layout="constrained")
    handles: dict[str, Any] = {}
    for ax, panel in zip(axes.flat, panels, strict=False):
        for a in (x for x in arms if x.where == panel):
            st = {"color": colors.get(a.label), "linestyle": "-", **styles.get(a.label, {})}
            mean, std, _ = curve_band(a.values)
            if per_seed:
                for row in a.values:
                    ok = np.isfinite(row)
                    ax.plot(a.steps[ok], row[ok], color=st["color"], linestyle=st["linestyle"],
                            linewidth=0.6, alpha=0.35)
            ok = np.isfinite(mean)
            (h,) = ax.plot(a.steps[ok], mean[ok], color=st["color"],
                           linestyle=st["linestyle"], linewidth=2.0)
            band = ok & np.isfinite(std)
            if band.any():
                ax.fill_between(a.steps[band], (mean - std)[band], (mean + std)[band],
                                color=st["color"], alpha=0.18, linewidth=0)
            handles.setdefault(a.label, h)
        ax.set_title(panel)
        ax.set_xlabel("environment steps per seed")
        ax.set_ylabel(ylabel)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    mixed_note = (f"\n{MIXED} pooled from runs of different setups (MuJoCo version, torch "
                  "threads; the archive's provenance.json)" if any(a.mixed_setups for a in arms)
                  else "")
    fig.suptitle(title + "\nlines: mean over seeds; bands: ± one std over seeds (ddof 1)"
                 + ("; thin: each seed" if per_seed else "") + mixed_note, fontsize=11)
    shown = [lab for lab in labels if lab in handles]
    fig.legend([handles[lab] for lab in shown], [texts[lab] for lab in shown],
               loc="outside lower center", ncol=leg_cols, fontsize=8, frameon=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out


def run_cli(argv: list[str] | None, *, description: str, default_out: str, column: str,
            ylabel: str, title: str, per_seed: bool,
            prepare: Callable[[list[RunRecord], argparse.Namespace],
                              tuple[list[ArmCurve], dict[str, Any]]] | None = None) -> int:
    """The command line of the three figure scripts (same flags), ``prepare`` picks arms."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("paths", nargs="+", type=Path,
                    help="run directories, sweep directories or folders of run directories")
    ap.add_argument("--out", type=Path, default=ROOT / default_out,
                    help=f"PNG to write (default {default_out})")
    ap.add_argument("--column", default=column,
                    help=f"per-seed metrics.csv column to plot (default {column})")
    ap.add_argument("--smooth", type=int, default=1,
                    help="average each seed over its last N logged iterations (default 1: off)")
    ap.add_argument("--per-seed", action=argparse.BooleanOptionalAction, default=per_seed,
                    help=f"draw each seed's curve too (default {'on' if per_seed else 'off'})")
    if prepare is None:
        ap.add_argument("--by-preset", action="store_true",
                        help="one panel per task and --preset: the same arm under two "
                             "presets side by side")
    args = ap.parse_args(argv)
    try:
        records = find_runs(args.paths)
        if prepare is None:
            arms, kw = collect(records, args.column, args.smooth,
                               by_preset=args.by_preset), {}
        else:
            arms, kw = prepare(records, args)
        same = args.column == column
        out = plot(arms, args.out, ylabel=ylabel if same else args.column,
                   title=title if same else f"{args.column} vs environment steps",
                   per_seed=args.per_seed, **kw)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({len(arms)} arm-task curves, {len({a.env for a in arms})} tasks, "
          f"{len({a.where for a in arms})} panels)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(argv, description=__doc__.splitlines()[0],
                   default_out="docs/figures/fig4_returns.png", column=COLUMN,
                   ylabel="training episodic return (reward units)",
                   title="Fig. 4: training return vs environment steps",
                   per_seed=True)


if __name__ == "__main__":
    sys.exit(main())
