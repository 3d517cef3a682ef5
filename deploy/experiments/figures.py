"""The experiment figures (PNG), made to be read without the paper: titles and captions say
what is plotted, the x axis names each configuration, error bars are 95 % t intervals."""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from deploy.experiments.plan import Plan

_MARKERS = ("o", "s", "^", "D")
_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_SHADES = ("#f2f2f2", "#ffffff")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _groups(plan: Plan) -> list[tuple[str, int, int]]:
    """Consecutive runs of configurations with the same group: (name, first, last index)."""
    out: list[tuple[str, int, int]] = []
    for i, c in enumerate(plan.configs):
        if out and out[-1][0] == c.group:
            out[-1] = (c.group, out[-1][1], i)
        else:
            out.append((c.group, i, i))
    return out


def _tick(plan: Plan, key: str) -> str:
    cfg = plan.config(key)
    if plan.kind == "table1":
        # "7: bog 0 %, 1P 3E, TR+TS, PP" → "7\nbog 0\n1P 3E\nTR+TS"
        head, rest = cfg.label.split(": ", 1)
        bog, team, fb, _test = rest.split(", ")
        return f"{head}\n{bog.replace(' %', '%')}\n{team}\n{fb.replace('no feedback', 'none')}"
    policy, failure = key.split("/")
    return policy.replace("frontier-", "frontier-\n") + "\n" + failure


def _frame(plt: Any, plan: Plan, ax: Any) -> None:
    n = len(plan.configs)
    for j, (name, lo, hi) in enumerate(_groups(plan)):
        ax.axvspan(lo - 0.5, hi + 0.5, color=_SHADES[j % 2], zorder=0)
        ax.text(
            (lo + hi) / 2, 1.0, name, transform=ax.get_xaxis_transform(),
            ha="center", va="bottom", fontsize=8, color="0.3",
        )  # fmt: skip
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_xticks(range(n))
    ax.set_xticklabels([_tick(plan, c.key) for c in plan.configs], fontsize=7)
    ax.grid(axis="y", alpha=0.3)


def _series(
    ax: Any, plan: Plan, groups: Sequence[Mapping[str, Any]], metric: str, label_fmt: str
) -> float:
    """Plot mean ± CI per configuration, one series per density; the highest point drawn."""
    top = 0.0
    nd = len(plan.densities)
    for k, d in enumerate(plan.densities):
        off = (k - (nd - 1) / 2) * 0.22
        xs, ys, lo_err, hi_err = [], [], [], []
        for i, c in enumerate(plan.configs):
            g = next((g for g in groups if g["config"] == c.key and g["density"] == d), None)
            if g is None or g[metric]["mean"] is None:
                continue
            m = g[metric]["mean"]
            ci = g[metric]["ci95"]
            xs.append(i + off)
            ys.append(m)
            lo_err.append(m - ci[0] if ci else 0.0)
            hi_err.append(ci[1] - m if ci else 0.0)
            top = max(top, ci[1] if ci else m)
        ax.errorbar(
            xs, ys, yerr=[lo_err, hi_err], fmt=_MARKERS[k % 4], color=_COLOURS[k % 4],
            capsize=3, ms=5, lw=1, label=label_fmt.format(pct=round(100 * d)), zorder=3,
        )  # fmt: skip
    return top


def _caption(fig: Any, plan: Plan, extra: str) -> None:
    seeds = len(plan.seeds)
    base = (
        f"Mean over {seeds} seed(s) per configuration and obstacle density; error bars: 95 % "
        f"Student-t interval (none when fewer than 2 runs). Worlds "
        f"{plan.settings.world_size_m:g} m square, generated from the seed. "
    )
    if plan.kind == "table1":
        base += (
            "Configurations are the rows of the paper's Table 1: bog density, planners (P) and "
            "explorers (E), feedback enabled (TR = task reallocation, TS = task-score feedback, "
            "none = neither); bands: team size and failure test (PP poor performance, PF partial "
            "failure, CF complete failure). "
        )
    else:
        base += (
            "One planner, three explorers, full feedback, 5 % bog; exploration policy and "
            "failure class per column (none = no failure). "
        )
    wrap = max(90, int(fig.get_figwidth() * 18))
    fig.text(0.01, 0.01, "\n".join(textwrap.wrap(base + extra, wrap)), fontsize=7, va="bottom")


def _timeout_marks(ax: Any, plan: Plan, top: float) -> str:
    """Dashes at each configuration's timeout when it is near the data; else a caption note."""
    labelled = False
    for i, c in enumerate(plan.configs):
        if c.timeout_s <= 1.5 * top:
            label = None if labelled else "timeout"
            labelled = True
            ax.hlines(c.timeout_s, i - 0.45, i + 0.45, colors="red", linestyles="dashed",
                      lw=0.8, zorder=2, label=label)  # fmt: skip
    off = sorted({c.timeout_s for c in plan.configs if c.timeout_s > 1.5 * top})
    if not off:
        return "Red dashes: the simulation timeout (a run that times out counts at it). "
    return (
        f"Timeouts ({', '.join(f'{t:g} s' for t in off)}) are far above the data and not drawn; "
        "a run that times out counts at its timeout. "
    )


def metric_figure(
    plan: Plan,
    groups: Sequence[Mapping[str, Any]],
    metric: str,
    ylabel: str,
    title: str,
    path: Path,
    *,
    timeouts: bool = False,
    extra_caption: str = "",
) -> None:
    plt = _plt()
    width = max(8.0, 0.55 * len(plan.configs) + 2)
    fig, ax = plt.subplots(figsize=(width, 5.6), dpi=110)
    _frame(plt, plan, ax)
    top = _series(ax, plan, groups, metric, "{pct} % obstacles")
    note = _timeout_marks(ax, plan, top) if timeouts else ""
    ax.set_ylabel(ylabel)
    ax.set_title(title, pad=16)
    ax.set_ylim(0, max(ax.get_ylim()[1], 1.08 * top))
    ax.legend(fontsize=8, loc="upper left")
    fig.subplots_adjust(bottom=0.3, top=0.88, left=0.07, right=0.99)
    _caption(fig, plan, note + extra_caption)
    fig.savefig(path)
    plt.close(fig)


def workers_figure(plan: Plan, groups: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Planners and explorers employed over the run (like the paper's Fig 4), with the
    concurrent quantity of the configuration marked."""
    plt = _plt()
    width = max(8.0, 0.55 * len(plan.configs) + 2)
    fig, axes = plt.subplots(2, 1, figsize=(width, 7.5), dpi=110, sharex=True)
    for ax, metric, role, attr in (
        (axes[0], "planners_employed", "planners", "planners"),
        (axes[1], "explorers_employed", "explorers", "explorers"),
    ):
        _frame(plt, plan, ax)
        top = _series(ax, plan, groups, metric, "{pct} % obstacles")
        most = max(getattr(c, attr) for c in plan.configs)
        for i, c in enumerate(plan.configs):
            ax.hlines(getattr(c, attr), i - 0.45, i + 0.45, colors="black", lw=1.2, zorder=2,
                      label="at a time (Table 1)" if i == 0 else None)  # fmt: skip
        ax.set_ylabel(f"{role} employed")
        ax.set_ylim(0, 1.35 * max(top, most) + 0.5)
        ax.legend(fontsize=8, loc="upper left", ncol=3)
    axes[0].set_title(
        "Worker robots employed as planners and explorers over a run (distinct robots)", pad=16
    )
    fig.subplots_adjust(bottom=0.2, top=0.92, left=0.07, right=0.99, hspace=0.25)
    _caption(
        fig,
        plan,
        "A robot counts once per role however often it is given the role. Black bars: how many "
        "hold the role at any one time; more than that means reallocation brought in spares.",
    )
    fig.savefig(path)
    plt.close(fig)


def write_figures(plan: Plan, groups: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    prefix = "fig3_" if plan.kind == "table1" else "fig_"
    time_png = out / f"{prefix}time.png"
    area_png = out / f"{prefix}area.png"
    workers_png = out / ("fig4_workers.png" if plan.kind == "table1" else "fig_workers.png")
    metric_figure(
        plan, groups, "time_s", "exploration time (sim s)",
        "Exploration time per configuration (until the manager declares exploration "
        "complete, or the timeout)",
        time_png, timeouts=True,
    )  # fmt: skip
    metric_figure(
        plan, groups, "area_m2", "explored area (m²)",
        "Area explored per configuration (ground-truth cells seen by the team's sensors)",
        area_png,
    )  # fmt: skip
    workers_figure(plan, groups, workers_png)
    return [time_png, area_png, workers_png]
