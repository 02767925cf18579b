"""RUN/report.md: the paper's tables for one run (Tables 3-8 of the paper's LeoRover case, or its
two Dave-2 tables with the paper's numbers beside ours), with the best value of each column in
bold as the paper marks it, case counts and the plots."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from marmot_hub.evaluation.plots import GROUP_TITLES

CASES = {  # what one case (a row of the confusion counts) is under each protocol
    "per_recording": "A case is one recording: a misbehaving one counts its frames up to its first OOB frame.",
    "per_oob_episode": "A case is one OOB episode, counted from the car's restart (2 frames after it is back on the "
                       "road) to the OOB frame, when the car was in bounds for more than 100 frames before it; an "
                       "anomaly recording that never left the road is one non-misbehaving case. The nominal drive's "
                       "first 20 % of frames set the thresholds and the other 80 % are 10 nominal cases.",
}
FIELD_SHORT = {"fpr": "FPR", "tpr": "TPR", "precision": "Prec.", "f1": "F1", "auc_roc": "AUC-ROC", "auc_prc": "AUC-PRC"}
GROUP_SHORT = {"external_filter": "Ext. filter", "external_environmental": "Ext. environmental", "internal": "Internal"}


def _fmt(v, digits=2):
    return "–" if v is None or pd.isna(v) else f"{v:.{digits}f}"


def _table(header: list[str], rows: list[list], best: dict[int, str] | None = None) -> str:
    """Markdown table; `best` maps a column to 'max' or 'min': its best value(s) in bold."""
    best = best or {}
    cells = [[_fmt(v) if not isinstance(v, str) else v for v in row] for row in rows]
    for col, how in best.items():
        values = [row[col] for row in rows if row[col] is not None and not isinstance(row[col], str) and not pd.isna(row[col])]
        if values and len({_fmt(v) for v in values}) > 1:  # a column where all agree has no best
            target = _fmt(max(values) if how == "max" else min(values))
            for row, out in zip(rows, cells):
                if out[col] == target:
                    out[col] = f"**{out[col]}**"
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(c) + " |" for c in cells])


def _lookup(results: pd.DataFrame, monitor, circuit, group, misbehaved) -> dict:
    r = results[(results["monitor"] == monitor) & (results["circuit"] == circuit) & (results["group"] == group)
                & (results["misbehaved"] == misbehaved)]
    return r.iloc[0].to_dict() if len(r) else {}


def _count(counts: pd.DataFrame, circuit, group, misbehaved) -> int:
    c = counts[(counts["circuit"] == circuit) & (counts["group"] == group) & (counts["misbehaved"] == misbehaved)]
    return int(c["episodes"].sum())


def _unscored(results: pd.DataFrame, counts: pd.DataFrame, circuits, groups) -> list[str]:
    """`monitor on circuit / group` wherever the group has cases but the monitor scored none of them."""
    found = []
    for c in circuits:
        for g in groups:
            total = _count(counts, c, g, True) + _count(counts, c, g, False)
            rows = results[(results["circuit"] == c) & (results["group"] == g)]
            scored = rows.groupby("monitor", sort=False)["episodes"].sum()
            missing = [m for m, n in scored.items() if total and n == 0]
            if missing:
                found.append(f"{', '.join(missing)} on {c} / {GROUP_SHORT[g]}")
    return found


def render_report(metrics: dict, plots: list[Path], run: Path, case, calibration: dict | None = None,
                  supervision: dict | None = None) -> str:
    results, counts = pd.DataFrame(metrics["results"]), pd.DataFrame(metrics["episodes"])
    reaction = pd.DataFrame(metrics["reaction"])
    monitors, groups = list(metrics["thresholds"]), metrics["groups"]
    circuits = sorted(results["circuit"].unique())
    out = [f"# MarMot benchmark report: `{Path(run).name}`", "",
           f"Case study `{case.name}`: {case.title}. Protocol `{metrics['protocol']}` (SPEC §10): one threshold per monitor, "
           f"{metrics['threshold_margin']} x the largest AR-filtered score of the threshold cases; "
           "an alarm when a filtered score exceeds it. Best values in bold. `–`: undefined (no case in the cell).", ""]

    out += ["## Cases", "", CASES[metrics["protocol"]] + " Every case is filed by what happened in the closed loop: "
            "*misbehaving* when the car left the road. *Aimed at* is the set its configuration was meant for.", ""]
    rows = [[r["circuit"], r["group"], r["target"], "misbehaving" if r["misbehaved"] else "non-misbehaving", str(r["episodes"]),
             str(r["recordings"])] for r in metrics["episodes"]]
    out += [_table(["circuit", "group", "aimed at", "outcome", "cases", "recordings"], rows), ""]
    empty = [f"{c} / {GROUP_SHORT[g]} / {'misbehaving' if m else 'non-misbehaving'}"
             for c in circuits for g in groups for m in (True, False) if _count(counts, c, g, m) == 0]
    if empty:
        out += ["**Empty cells** (no drive of this run produced the outcome; nothing was forced): " + "; ".join(empty) + ".", ""]
    unscored = _unscored(results, counts, circuits, groups)
    if unscored:
        out += ["**Not scored** (the run holds no models for the monitor to watch those drivers with, e.g. a mutant "
                "trained with one seed has no ensemble and one without an MC-dropout twin no MC Dropout; the "
                "paper preset trains them for every mutant, a preset with `companion_seeds` for those whose drive "
                "left the road): " + "; ".join(unscored) + ".", ""]

    out += ["## Thresholds", "", _table(["monitor", "threshold"], [[m, _fmt(metrics["thresholds"][m], 5)] for m in monitors]), ""]

    for circuit in circuits:
        n = {g: _count(counts, circuit, g, True) for g in groups}
        out += [f"## Effectiveness (RQ1, RQ2): {circuit}", "",
                f"Nominal FPR over {_count(counts, circuit, 'nominal', False)} nominal cases; TPR, precision and F1 "
                "over the misbehaving cases of each group (" + ", ".join(f"{GROUP_SHORT[g]} {n[g]}" for g in groups) + ").", ""]
        header, rows, best = ["monitor", "Nominal FPR"], [], {1: "min"}
        for g in groups:
            header += [f"{GROUP_SHORT[g]} TPR", "Prec.", "F1"]
        for k in range(2, 2 + 3 * len(groups)):
            best[k] = "max"
        for m in monitors:
            row = [m, _lookup(results, m, circuit, "nominal", False).get("fpr")]
            for g in groups:
                r = _lookup(results, m, circuit, g, True)
                row += [r.get("tpr"), r.get("precision"), r.get("f1")]
            rows.append(row)
        out += [_table(header, rows, best), ""]

        out += [f"## AUC (paper method): {circuit}", "", "Misbehaving cases of each group against the circuit's nominal ones.", ""]
        header, rows = ["monitor"] + [f"{GROUP_SHORT[g]} {k}" for g in groups for k in ("AUC-ROC", "AUC-PRC")], []
        for m in monitors:
            rows.append([m] + [_lookup(results, m, circuit, g, True).get(k) for g in groups for k in ("auc_roc", "auc_prc")])
        out += [_table(header, rows, {k: "max" for k in range(1, len(header))}), ""]
        out += ["Exact areas beside the paper's (rank-based ROC-AUC, average precision): with few cases the "
                "paper's 500-threshold method is coarse (one positive always gives AUC-PRC 0; the lowest case is "
                "never above a threshold).", ""]
        header = ["monitor"] + [f"{GROUP_SHORT[g]} {k}" for g in groups for k in ("ROC-AUC", "AP")]
        rows = [[m] + [_lookup(results, m, circuit, g, True).get(k) for g in groups for k in ("auc_roc_rank", "average_precision")]
                for m in monitors]
        out += [_table(header, rows, {k: "max" for k in range(1, len(header))}), ""]

    for circuit in circuits:
        out += [f"## Reaction (RQ4): {circuit}", "", "AUC-PRC when the alarm must come the given number of frames before the "
                f"OOB frame that ends the case ({case.fps} frames = 1 s).", ""]
        for g in groups:
            header = ["monitor"] + [str(r) for r in case.reaction_frames]
            rows = []
            for m in monitors:
                r = reaction[(reaction["monitor"] == m) & (reaction["circuit"] == circuit) & (reaction["group"] == g)]
                rows.append([m] + [r.loc[r["reaction_frames"] == f, "auc_prc"].iloc[0] if len(r) else None for f in case.reaction_frames])
            out += [f"**{GROUP_TITLES[g]}** ({_count(counts, circuit, g, True)} misbehaving)", "",
                    _table(header, rows, {k: "max" for k in range(1, len(header))}), ""]

    for circuit in circuits:
        out += [f"## Misbehaving vs non-misbehaving (RQ5): {circuit}", "", "FPR: alarms on the group's non-misbehaving "
                "cases; AUCs separate its misbehaving cases (positives) from its non-misbehaving ones.", ""]
        header, rows, best = ["monitor"], [], {}
        for g in groups:
            header += [f"{GROUP_SHORT[g]} FPR ({_count(counts, circuit, g, False)})", "AUC-ROC", "AUC-PRC"]
        for i in range(len(groups)):
            best.update({1 + 3 * i: "min", 2 + 3 * i: "max", 3 + 3 * i: "max"})
        for m in monitors:
            row = [m]
            for g in groups:
                r = _lookup(results, m, circuit, g, False)
                row += [r.get("fpr"), r.get("auc_roc"), r.get("auc_prc")]
            rows.append(row)
        out += [_table(header, rows, best), ""]

    if metrics["cost"]:
        out += ["## Cost (RQ3)", "", "Online, one frame at a time on this machine's CPU, the source inference included. "
                f"The budget is one frame period, {1000 / case.fps:.1f} ms at {case.fps} FPS; on the LeoRover the paper "
                "measured ~90 ms for an MR monitor.", ""]
        rows = [[c["monitor"], _fmt(c["ms_per_frame"], 3), _fmt(c["cpu_percent"], 0), _fmt(c["rss_mb"], 0)] for c in metrics["cost"]]
        out += [_table(["monitor", "ms per frame", "CPU %", "RSS MB"], rows), ""]

    out += _paper_section(results, case, circuits)
    out += _frontier_section(calibration) if calibration and (calibration["anomalies"] or calibration["mutants"]) else []
    out += _supervision_section(supervision) if supervision else []
    out += ["## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots] + [""]
    return "\n".join(out)


def _paper_section(results: pd.DataFrame, case, circuits: list[str]) -> list[str]:
    """The paper's tables of the case study, each cell `ours (paper)`, on each circuit."""
    out = []
    for table in case.paper_tables():
        columns = [c.split("/") for c in table["columns"]]
        header = ["monitor"] + [f"{GROUP_SHORT.get(g, 'Nominal')} {FIELD_SHORT[field]}" for g, field in columns]
        for circuit in circuits:
            rows = []
            for monitor, paper in table["rows"].items():
                ours = [_lookup(results, monitor, circuit, g, g != "nominal").get(field) for g, field in columns]
                rows.append([monitor] + [f"{_fmt(o)} ({_fmt(p)})" for o, p in zip(ours, paper)])
            out += [f"## The paper's table beside ours: {table['title']} ({circuit})", "",
                    "Each cell: this run (the paper). The paper drove ThirdEye's Udacity simulator with its models; "
                    "this run drives the road world with its own.", "", _table(header, rows), ""]
    return out


def _frontier_section(calibration: dict) -> list[str]:
    """What `marmot calibrate` and `marmot mutate` found (RUN/calibration.json)."""
    out = ["## Frontier (calibration and mutant search)", "",
           "Anomaly intensities where the original model leaves the road in >= 80 % of the seeded probe laps "
           "(misbehaving) and the strongest probed where it does in <= 20 % (non-misbehaving); corruption "
           "severities past 5 extend the paper's levels. A kind missing from a role found no such intensity.", ""]
    rows = [[a["circuit"], a["group"], a["kind"] + "".join(f" {a[k]}" for k in ("placement", "side") if a.get(k)), a["role"],
             f"{a['intensity']:g}", ", ".join(map(str, a.get("paper_levels", []))) or "–", f"{a['oob_rate']:.2f}", str(a["laps"])]
            for a in calibration["anomalies"]]
    out += [_table(["circuit", "group", "kind", "role", "intensity", "paper's severities", "OOB rate", "laps"], rows), ""]
    if calibration["mutants"]:
        out += ["Mutants (DeepCrime search): killed when their OOB laps are significantly more than the original's "
                "(one-sided Fisher exact test, alpha 0.05)."
                + (f" A killed configuration whose steering correlates below {calibration['responsive_correlation']:g} with "
                   "the original's has collapsed and joins no set." if "responsive_correlation" in calibration else ""), ""]
        rows = [[m["operator"], f"{m['parameter']:g}", m["role"], str(m["killed"]), f"{m['p_value']:.3g}", f"{m['oob_rate']:.2f}",
                 f"{m['original_oob_rate']:.2f}", f"{m['steering_correlation']:.2f}",
                 "–" if m["median_frames_to_oob"] is None else f"{m['median_frames_to_oob']:g}", str(m["seeds"])]
                for m in calibration["mutants"]]
        out += [_table(["operator", "parameter", "role", "killed", "p", "OOB rate", "original OOB rate",
                        "steering corr.", "median frames to OOB", "seeds"], rows), ""]
    return out


def _supervision_section(supervision: dict) -> list[str]:
    """What `marmot supervise` measured (RUN/supervision.json), at the run's thresholds."""
    results = pd.DataFrame(supervision["results"])
    at_threshold = results[(results["scale"] == 1.0) & (results["circuit"] == "all")]
    out = ["## Supervision (closed loop)", "",
           "Every evaluation scenario driven again (same seed, anomaly and driver) with the monitor online and the "
           "safety action on its alarms: `slow` caps the speed, `stop` brakes to a standstill (the drive ends), "
           "`handover` gives the expert the wheel for a hold time; the vehicle reacts `latency` frames after an alarm. "
           "*Prevented*: misbehaving scenarios that no longer leave the road. On the other scenarios (nominal and "
           "non-misbehaving): interventions per lap, laps not driven (stops), seconds lost (slower laps) and new "
           "failures. At the run's thresholds; the plots sweep them.", ""]
    rows = []
    for (monitor, action, latency), r in at_threshold.groupby(["monitor", "action", "latency"], sort=True):
        every, nominal = r[r["group"] == "all"].iloc[0], r[r["group"] == "nominal"]
        per_lap = nominal["interventions_per_lap"].iloc[0] if len(nominal) else None
        rows.append([monitor, action, str(latency), f"{every['prevented']}/{every['failures']}", every["prevented_rate"],
                     _fmt(every["alarm_to_averted_oob_s"], 1), per_lap, _fmt(every["laps_lost"]),
                     _fmt(every["seconds_lost"], 1), str(every["new_failures"])])
    out += [_table(["monitor", "action", "latency", "prevented", "rate", "alarm to averted OOB (s)", "interventions per nominal lap",
                    "laps lost", "seconds lost", "new failures"], rows, {4: "max", 6: "min"}), ""]
    return out
