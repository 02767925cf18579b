"""The paper's evaluation protocols (paper §4.6, SPEC §8 and §10): LeoRover "per recording" and
Dave-2 "per OOB episode", which differ only in the cases they cut from the recordings (`cases.py`).

Everything is computed from RUN/episodes.parquet and RUN/scores.parquet alone: thresholds from
the threshold cases, alarms per case, FPR/TPR/precision/F1, AUCs by the paper's 500-threshold
method, reaction curves (RQ4) and the misbehaving/non-misbehaving frontier (RQ5).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from marmot_hub.errors import MarmotError
from marmot_hub.evaluation.cases import PROTOCOLS, counted_span, protocol_cases

ANOMALY_GROUPS = ("external_filter", "external_environmental", "internal")


def check_protocol(case) -> None:
    """The evaluation stages (calibrate, mutate, evaluation recordings, evaluate) need a protocol
    built here; a case study whose protocol is not gets one clear line, before anything is written."""
    if case.protocol not in PROTOCOLS:
        raise MarmotError(f"case study {case.name}: its evaluation protocol {case.protocol!r} is not built yet "
                          f"(built: {', '.join(PROTOCOLS)}); `marmot record` and `marmot train` work for it")


THRESHOLD_MARGIN = 1.1
AUC_THRESHOLDS = 500


def span_maximum(filtered: np.ndarray, span: tuple[int, int]) -> float:
    """Largest filtered score over a span of frames; NaN when it is empty."""
    start, stop = span
    return float(filtered[start:stop].max()) if stop > start else float("nan")


def _ratio(num, den):
    return None if den == 0 else num / den


def _first_per_x(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The first point for each distinct x, sorted by x."""
    first = {}
    for x, y in points:
        first.setdefault(x, y)
    return sorted(first.items())


def paper_curves(positives: list[float], negatives: list[float]) -> tuple[list, list]:
    """ROC (FPR, TPR) and PR (TPR, precision) points by the paper's method: 500 thresholds evenly
    from the smallest to the largest recording maximum (step range/498, as the reference
    scripts), alarm when > threshold; undefined points dropped, the first point per x kept,
    sorted by x. NaN maxima (no counted frame) are positives that are always missed."""
    pos, neg = np.asarray(positives, float), np.asarray(negatives, float)
    values = np.concatenate([pos, neg])
    values = values[np.isfinite(values)]
    if len(pos) == 0 or len(neg) == 0 or len(values) == 0:
        return [], []
    lo, hi = values.min(), values.max()
    roc, prc = [], []
    for t in lo + (hi - lo) / (AUC_THRESHOLDS - 2) * np.arange(AUC_THRESHOLDS):
        tp, fp = int((pos > t).sum()), int((neg > t).sum())
        roc.append((fp / len(neg), tp / len(pos)))
        if tp + fp:
            prc.append((tp / len(pos), tp / (tp + fp)))
    return _first_per_x(roc), _first_per_x(prc)


def paper_auc(positives: list[float], negatives: list[float]) -> tuple[float | None, float | None]:
    """(AUC-ROC, AUC-PRC): trapezoidal areas under paper_curves; None where there is no curve."""
    return tuple(float(np.trapezoid([y for _, y in pts], [x for x, _ in pts])) if pts else None
                 for pts in paper_curves(positives, negatives))


def exact_auc(positives: list[float], negatives: list[float]) -> tuple[float | None, float | None]:
    """(rank-based ROC-AUC, average precision): the exact areas, reported beside the paper's
    (never instead). A positive with no counted frame ranks below everything."""
    pos = np.nan_to_num(np.asarray(positives, float), nan=-np.inf)
    neg = np.asarray(negatives, float)
    if len(pos) == 0 or len(neg) == 0:
        return None, None
    roc = float(((pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()) / (len(pos) * len(neg)))
    ap, found = 0.0, 0
    for t in np.unique(pos[np.isfinite(pos)])[::-1]:  # each distinct positive score, highest first
        tp, fp = int((pos >= t).sum()), int((neg >= t).sum())
        ap += (tp - found) / len(pos) * tp / (tp + fp)
        found = tp
    return roc, ap


class Evaluation:
    """Alarms and metrics of every monitor of a scored run, over the cases its protocol cuts."""

    def __init__(self, episodes: pd.DataFrame, scores: pd.DataFrame, reaction_frames: tuple[int, ...],
                 margin: float = THRESHOLD_MARGIN, protocol: str = "per_recording",
                 groups: tuple[str, ...] = ANOMALY_GROUPS):
        """reaction_frames: the RQ4 steps (the case study's reaction window in frames); groups: the
        anomaly groups of the case study."""
        self.episodes, self.margin, self.reaction_frames = episodes.reset_index(drop=True), margin, reaction_frames
        self.protocol, self.groups = protocol, groups
        self.cases = protocol_cases(self.episodes, protocol)
        self.filtered = {}  # (monitor, dataset, episode_index) -> filtered scores in frame order
        for (monitor, dataset, index), rows in scores.sort_values("frame_index").groupby(["monitor", "dataset", "episode_index"]):
            self.filtered[monitor, dataset, int(index)] = rows["score_filtered"].to_numpy(np.float64)
        self.monitors = list(dict.fromkeys(scores["monitor"]))
        self.circuits = sorted(set(self.cases.loc[self.cases["group"] != "threshold", "circuit"]))
        self.thresholds = {m: self.threshold(m) for m in self.monitors}

    def filtered_scores(self, monitor: str, case) -> np.ndarray:
        """A recording's filtered scores in frame order (of the recording a case is cut from)."""
        key = (monitor, case["dataset"], int(case["episode_index"]))
        if key not in self.filtered:
            raise MarmotError(f"scores.parquet: no scores of monitor {monitor} for episode {key[1]}/{key[2]}")
        return self.filtered[key]

    def case_scores(self, monitor: str, case) -> np.ndarray:
        """The filtered scores of all of a case's frames."""
        return self.filtered_scores(monitor, case)[int(case["start"]):int(case["end"])]

    def threshold(self, monitor: str) -> float | None:
        """margin x the largest filtered score over every frame of the threshold cases."""
        rows = self.cases[self.cases["group"] == "threshold"]
        if rows.empty:
            return None
        return float(self.margin * max(self.case_scores(monitor, c).max() for _, c in rows.iterrows()))

    def select(self, circuit: str, group: str, misbehaved: bool | None = None, monitor: str | None = None) -> pd.DataFrame:
        """The cases of a circuit and group (and outcome); with `monitor`, those it scored (a monitor
        with no models for a mutant driver left that driver's drives out)."""
        c = self.cases
        mask = (c["circuit"] == circuit) & (c["group"] == group)
        if misbehaved is not None:
            mask &= c["misbehaved"] == misbehaved
        if monitor is not None:
            mask &= np.array([(monitor, d, int(i)) in self.filtered for d, i in zip(c["dataset"], c["episode_index"])], bool)
        return c[mask]

    def maxima(self, monitor: str, rows: pd.DataFrame, reaction_frames: int = 0) -> list[float]:
        return [span_maximum(self.filtered_scores(monitor, c), counted_span(c, reaction_frames)) for _, c in rows.iterrows()]

    def alarms(self, monitor: str, rows: pd.DataFrame) -> int:
        """Cases with an alarm (filtered score > threshold) in a counted frame."""
        t = self.thresholds[monitor]
        return 0 if t is None else int(sum(m > t for m in self.maxima(monitor, rows)))

    def results(self) -> list[dict]:
        rows = []
        for monitor in self.monitors:
            for circuit in self.circuits:
                nominal = self.select(circuit, "nominal", monitor=monitor)
                fp = self.alarms(monitor, nominal)
                tn = len(nominal) - fp
                base = {"monitor": monitor, "circuit": circuit}
                rows.append(_row(base, "nominal", False, len(nominal), fp=fp, tn=tn))
                negatives = self.maxima(monitor, nominal)
                for group in self.groups:
                    mis, non = self.select(circuit, group, True, monitor), self.select(circuit, group, False, monitor)
                    tp, positives = self.alarms(monitor, mis), self.maxima(monitor, mis)
                    rows.append(_row(base, group, True, len(mis), tp=tp, fn=len(mis) - tp, fp=fp, tn=tn,
                                     auc=paper_auc(positives, negatives), exact=exact_auc(positives, negatives)))
                    fp_non, others = self.alarms(monitor, non), self.maxima(monitor, non)
                    rows.append(_row(base, group, False, len(non), fp=fp_non, tn=len(non) - fp_non,
                                     auc=paper_auc(positives, others), exact=exact_auc(positives, others)))
        return rows

    def reaction(self) -> list[dict]:
        """AUC-PRC of misbehaving cases against the nominal ones, alarms needed r frames early."""
        rows = []
        for monitor in self.monitors:
            for circuit in self.circuits:
                negatives = self.maxima(monitor, self.select(circuit, "nominal", monitor=monitor))
                for group in self.groups:
                    mis = self.select(circuit, group, True, monitor)
                    for r in self.reaction_frames:
                        rows.append({"monitor": monitor, "circuit": circuit, "group": group, "reaction_frames": r,
                                     "auc_prc": paper_auc(self.maxima(monitor, mis, r), negatives)[1]})
        return rows


def _row(base: dict, group: str, misbehaved: bool, episodes: int, *, tp=None, fn=None, fp=None, tn=None,
         auc=(None, None), exact=(None, None)) -> dict:
    """One results row of SPEC §8; what a row kind does not define stays null."""
    fpr = _ratio(fp, fp + tn)
    defined = tp is not None and tp + fn > 0  # no misbehaving recording: nothing to detect, nothing to rate
    tpr = _ratio(tp, tp + fn) if defined else None
    precision = _ratio(tp, tp + fp) if defined else None
    f1 = _ratio(2 * tp, 2 * tp + fp + fn) if defined else None  # = 2PR/(P+R), and 0 when nothing is detected
    return {**base, "group": group, "misbehaved": misbehaved, "episodes": episodes, "tp": tp, "fn": fn, "fp": fp,
            "tn": tn, "fpr": fpr, "tpr": tpr, "precision": precision, "f1": f1, "auc_roc": auc[0], "auc_prc": auc[1],
            "auc_roc_rank": exact[0], "average_precision": exact[1]}


def episode_counts(ev: Evaluation) -> list[dict]:
    """Cases per (circuit, group, aim, outcome) and the recordings they come from: what each cell
    of the tables rests on (per recording, the two are equal)."""
    c = ev.cases.assign(target=ev.cases["target"].fillna("-"),
                        recording=ev.cases["dataset"] + "/" + ev.cases["episode_index"].astype(str))
    counts = c.groupby(["circuit", "group", "target", "misbehaved"]).agg(
        episodes=("start", "size"), recordings=("recording", "nunique")).reset_index()
    return [{k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()} for row in counts.to_dict("records")]


def evaluation_of(episodes: pd.DataFrame, scores: pd.DataFrame, case, margin: float = THRESHOLD_MARGIN) -> Evaluation:
    """The evaluation of a case study's run under its protocol, over its anomaly groups."""
    return Evaluation(episodes, scores, case.reaction_frames, margin, case.protocol, case.evaluation_groups)


def compute_metrics(episodes: pd.DataFrame, scores: pd.DataFrame, case, cost: dict | None = None,
                    margin: float = THRESHOLD_MARGIN) -> dict:
    """metrics.json (SPEC §8) of a case study's run from the two result tables (and the measured cost)."""
    return metrics_of(evaluation_of(episodes, scores, case, margin), case, cost)


def metrics_of(ev: Evaluation, case, cost: dict | None = None) -> dict:
    """metrics.json of an evaluation already built (the report's plots use the same one)."""
    cost = cost or {}
    return {"protocol": ev.protocol, "case_study": case.name, "threshold_margin": ev.margin, "thresholds": ev.thresholds,
            "groups": list(ev.groups), "results": ev.results(), "reaction": ev.reaction(),
            "cost": [{"monitor": m, **cost[m]} for m in ev.monitors if m in cost],
            "episodes": episode_counts(ev)}
