"""The report's figures (matplotlib, Agg): reaction curves, nominal score distributions, ROC and
PR curves, cost bars. Each is a PNG under RUN/plots/ with labelled axes, a legend and a title."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from marmot_hub.evaluation.protocol import Evaluation, paper_curves  # noqa: E402
from marmot_hub.faults import failpoint  # noqa: E402

GROUP_TITLES = {"external_filter": "external filter anomalies", "external_environmental": "environmental anomalies",
                "internal": "internal anomalies (mutants)"}


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    failpoint("plot-write")
    tmp.replace(path)
    return path


def _colors(monitors):
    cmap = plt.get_cmap("tab20")
    return {m: cmap(i % 20) for i, m in enumerate(monitors)}


def reaction_curves(reaction: pd.DataFrame, circuits, groups, out: Path) -> list[Path]:
    """AUC-PRC against reaction frames, one figure per anomaly group, a panel per circuit (RQ4)."""
    paths, colors = [], _colors(reaction["monitor"].unique())
    for group in groups:
        fig, axes = plt.subplots(1, len(circuits), figsize=(5.5 * len(circuits), 4), squeeze=False)
        for ax, circuit in zip(axes[0], circuits):
            rows = reaction[(reaction["group"] == group) & (reaction["circuit"] == circuit)]
            for monitor, r in rows.groupby("monitor", sort=False):
                ax.plot(r["reaction_frames"], r["auc_prc"].astype(float), marker="o", ms=3, label=monitor, color=colors[monitor])
            ax.set(title=f"{circuit}", xlabel="reaction frames before OOB", ylabel="AUC-PRC", ylim=(-0.02, 1.02))
            ax.grid(alpha=0.3)
        axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.suptitle(f"Reaction (RQ4): {GROUP_TITLES[group]}")
        paths.append(_save(fig, out / f"reaction_{group}.png"))
    return paths


def nominal_distributions(ev: Evaluation, out: Path) -> Path:
    """Filtered scores of the threshold and nominal cases per monitor, with the threshold (paper appendix)."""
    monitors = ev.monitors
    cols = 4
    rows_n = -(-len(monitors) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4 * cols, 2.8 * rows_n), squeeze=False)
    nominal = ev.cases[ev.cases["group"].isin(["nominal", "threshold"])]
    for ax, monitor in zip(axes.flat, monitors):
        for group, color in (("threshold", "tab:gray"), ("nominal", "tab:blue")):
            rows = nominal[nominal["group"] == group]
            if len(rows):
                values = np.concatenate([ev.case_scores(monitor, c) for _, c in rows.iterrows()])
                ax.hist(values, bins=40, alpha=0.6, color=color, label=f"{group} frames")
        if ev.thresholds[monitor] is not None:
            ax.axvline(ev.thresholds[monitor], color="tab:red", ls="--", label="threshold")
        ax.set(title=monitor, xlabel="filtered score", ylabel="frames")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(monitors):]:
        ax.axis("off")
    fig.suptitle("Filtered scores under nominal conditions")
    return _save(fig, out / "nominal_scores.png")


def roc_pr_curves(ev: Evaluation, out: Path) -> list[Path]:
    """ROC and PR curves of each anomaly group's misbehaving cases against the nominal ones."""
    paths, colors = [], _colors(ev.monitors)
    for circuit in ev.circuits:
        fig, axes = plt.subplots(2, len(ev.groups), figsize=(5 * len(ev.groups), 8), squeeze=False)
        for j, group in enumerate(ev.groups):
            for monitor in ev.monitors:
                mis, nominal = ev.select(circuit, group, True, monitor), ev.select(circuit, "nominal", monitor=monitor)
                roc, prc = paper_curves(ev.maxima(monitor, mis), ev.maxima(monitor, nominal))
                for ax, pts in ((axes[0][j], roc), (axes[1][j], prc)):
                    if pts:
                        ax.plot(*zip(*pts), label=monitor, color=colors[monitor], lw=1.2)
            axes[0][j].set(title=f"ROC: {GROUP_TITLES[group]}", xlabel="false positive rate", ylabel="true positive rate")
            axes[1][j].set(title=f"PR: {GROUP_TITLES[group]}", xlabel="recall (TPR)", ylabel="precision")
            for ax in axes[:, j]:
                ax.set(xlim=(-0.02, 1.02), ylim=(-0.02, 1.02))
                ax.grid(alpha=0.3)
        axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.suptitle(f"{circuit}: misbehaving cases against nominal ones")
        paths.append(_save(fig, out / f"roc_pr_{circuit}.png"))
    return paths


def cost_bars(cost: list[dict], fps: int, out: Path) -> Path:
    """Online ms per frame of each monitor, with the budget of one frame period (RQ3)."""
    budget_ms = 1000 / fps
    fig, ax = plt.subplots(figsize=(8, 4))
    names = [c["monitor"] for c in cost]
    ax.bar(names, [c["ms_per_frame"] for c in cost], color="tab:blue", label="this machine (CPU)")
    ax.axhline(budget_ms, color="tab:red", ls="--", label=f"{fps} FPS budget ({budget_ms:g} ms)")
    ax.set(title="Online cost per frame (RQ3)", xlabel="monitor", ylabel="ms per frame", yscale="log")
    ax.tick_params(axis="x", rotation=45)
    ax.legend()
    return _save(fig, out / "cost.png")


def frontier_curves(calibration: dict, out: Path) -> Path:
    """OOB rate of the original model against anomaly intensity per kind (a panel per circuit and
    group), and of the mutants against their parameter: what calibration and the mutant search probed."""
    curves: dict[tuple[str, str], dict[str, list]] = {}
    for p in calibration["probes"]:
        part = p["search"].split(":")
        if part[0] == "anomaly":
            group = p.get("group", "external_environmental" if len(part) > 3 else "external_filter")  # older probes: no group
            panel, label = (part[2], group.removeprefix("external_")), ":".join([part[1], *part[3:]])
        elif part[1] != "original":
            panel, label = ("mutants", "parameter"), part[1]
        else:
            continue
        curves.setdefault(panel, {}).setdefault(label, []).append((p["value"], p["oob_rate"]))
    panels = sorted(curves)
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(5 * max(1, len(panels)), 4), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        colors = _colors(sorted(curves[panel]))
        for label, points in sorted(curves[panel].items()):
            xs, ys = zip(*sorted(points))
            ax.plot(xs, ys, marker="o", ms=3, label=label, color=colors[label])
        ax.axhline(0.8, color="tab:red", ls=":", lw=1)
        ax.axhline(0.2, color="tab:green", ls=":", lw=1)
        ax.set(title=" ".join(panel), xlabel="intensity (corruption severity; environmental 0-1; weather %)" if panel[0] != "mutants"
               else "mutation parameter", ylabel="OOB rate of probe laps", ylim=(-0.05, 1.05))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.suptitle("Frontier: OOB rate against intensity (red: misbehaving level, green: non-misbehaving)")
    return _save(fig, out / "frontier.png")


def supervision_frontiers(supervision: dict, out: Path) -> list[Path]:
    """Safety against availability, one figure per (action, latency): the rate of failures
    prevented (all circuits and groups) against the interventions per nominal lap, a line per
    monitor over the swept thresholds (the run's threshold circled)."""
    results = pd.DataFrame(supervision["results"])
    pooled = results[(results["circuit"] == "all")]
    paths, colors = [], _colors(sorted(pooled["monitor"].unique()))
    for (action, latency), rows in pooled.groupby(["action", "latency"]):
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for monitor, r in rows.groupby("monitor"):
            safety = r[r["group"] == "all"].set_index("scale")["prevented_rate"].astype(float)
            availability = r[r["group"] == "nominal"].set_index("scale")["interventions_per_lap"].astype(float)
            points = pd.concat([availability.rename("x"), safety.rename("y")], axis=1).dropna().sort_index()
            ax.plot(points["x"], points["y"], marker="o", ms=3, label=monitor, color=colors[monitor])
            if 1.0 in points.index:
                ax.plot(points.loc[1.0, "x"], points.loc[1.0, "y"], marker="o", ms=9, mfc="none", color=colors[monitor])
        if not ax.lines:  # every nominal scenario misbehaved: no lap to count false interventions on
            ax.text(0.5, 0.5, "no nominal scenario without misbehaviour:\ninterventions per nominal lap undefined",
                    ha="center", va="center", transform=ax.transAxes)
        ax.set(xlabel="interventions per nominal lap", ylabel="failures prevented (rate)", ylim=(-0.05, 1.05),
               title=f"Supervision: {action}, latency {latency} frames (circled: the run's threshold)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
        paths.append(_save(fig, out / f"supervision_{action}_latency{latency}.png"))
    return paths


def camera_views(views: dict[str, np.ndarray], title: str, out: Path) -> Path:
    """Camera frames side by side, each under its caption (`marmot view`)."""
    columns = min(3, len(views))
    rows = -(-len(views) // columns)
    h, w = next(iter(views.values())).shape[:2]
    fig, axes = plt.subplots(rows, columns, figsize=(columns * w / 80, rows * (h / 80 + 0.6)), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (caption, frame) in zip(axes.flat, views.items()):
        ax.imshow(frame)
        ax.set_title(caption, fontsize=9)
    fig.suptitle(title, fontsize=10)
    return _save(fig, out)
