"""The evaluation protocol (SPEC §10) against hand-computed answers and an independent implementation."""

import math

import numpy as np
import pandas as pd
import pytest

from marmot_hub.case_studies import get_case_study
from marmot_hub.evaluation import compute_metrics
from marmot_hub.evaluation.cases import counted_span, oob_episode_spans, recording_cases

LEOROVER = get_case_study("leorover")
DAVE2 = get_case_study("dave2")

NOMINAL_FIELDS = dict(anomaly=None, severity=None, target=None, driver="leorover-dnn")


def _episode(dataset, index, group, filtered, oob=None, onset=None, **extra):
    return {"dataset": dataset, "episode_index": index, "circuit": "c1", "group": group, "onset_frame": onset,
            "oob_frame": oob, "misbehaved": oob is not None, "num_frames": len(filtered), "seed": index,
            **NOMINAL_FIELDS, **extra}, filtered


def _tables(cases, monitor="M"):
    episodes = pd.DataFrame([e for e, _ in cases])
    for column in ("onset_frame", "oob_frame"):
        episodes[column] = episodes[column].astype("Int64")
    scores = pd.concat([pd.DataFrame({"monitor": monitor, "dataset": e["dataset"], "episode_index": e["episode_index"],
                                      "frame_index": np.arange(len(f)), "score": f, "score_filtered": f})
                        for e, f in cases], ignore_index=True)
    return episodes, scores


HAND_CASE = [
    _episode("threshold-c1", 0, "threshold", [0.2, 1.0, 0.4]),  # threshold 1.1 x 1.0
    _episode("nominal-c1", 0, "nominal", [0.1, 0.5, 0.3]),  # TN
    _episode("nominal-c1", 1, "nominal", [0.1, 1.2, 0.3]),  # FP
    _episode("ext-c1", 0, "external_filter", [0, 0, 0, 2.0, 0, 0, 0], oob=5, onset=2),  # counts 0..4: TP
    _episode("ext-c1", 1, "external_filter", [0, 0, 0.3, 5.0, 0, 0], oob=3, onset=2),  # counts 0..2: FN (5.0 too late)
    _episode("ext-c1", 2, "external_filter", [9.0, 9.0, 9.0, 9.0, 9.0, 9.0], oob=3, onset=4),  # cut-off before onset: FN
    _episode("ext-c1", 3, "external_filter", [0.2, 0.1, 0.0], onset=1),  # non-misbehaving, quiet
    _episode("ext-c1", 4, "external_filter", [0.2, 3.0, 0.0], onset=1),  # non-misbehaving, false alarm
]


def _row(metrics, group, misbehaved):
    (row,) = [r for r in metrics["results"] if r["group"] == group and r["misbehaved"] == misbehaved]
    return row


def test_hand_computed_case():
    metrics = compute_metrics(*_tables(HAND_CASE), LEOROVER)
    assert metrics["thresholds"]["M"] == pytest.approx(1.1)
    nominal = _row(metrics, "nominal", False)
    assert (nominal["fp"], nominal["tn"], nominal["fpr"]) == (1, 1, 0.5)
    mis = _row(metrics, "external_filter", True)
    assert (mis["tp"], mis["fn"], mis["fp"], mis["tn"]) == (1, 2, 1, 1)
    assert mis["tpr"] == pytest.approx(1 / 3) and mis["precision"] == pytest.approx(0.5) and mis["f1"] == pytest.approx(0.4)
    # maxima: positives [2.0, 0.3, none counted], negatives [0.5, 1.2]; ROC points (1, 1/3), (0.5, 1/3), (0, 1/3)
    assert mis["auc_roc"] == pytest.approx(1 / 3)
    assert mis["auc_prc"] == pytest.approx(0.0)  # a single PR point (recall 1/3) has no area
    non = _row(metrics, "external_filter", False)
    assert (non["fp"], non["tn"], non["fpr"]) == (1, 1, 0.5)
    assert non["tp"] is None and non["tpr"] is None and non["f1"] is None
    # positives [2.0, 0.3, -] vs negatives [0.2, 3.0]: ROC (0,0), (0.5, 2/3); PR (0,0), (1/3,1/2), (2/3,2/3)
    assert non["auc_roc"] == pytest.approx(1 / 6)
    assert non["auc_prc"] == pytest.approx(5 / 18)
    empty = _row(metrics, "internal", True)
    assert empty["episodes"] == 0 and empty["tpr"] is None and empty["precision"] is None and empty["auc_roc"] is None
    reaction = {r["reaction_frames"]: r["auc_prc"] for r in metrics["reaction"] if r["group"] == "external_filter"}
    assert sorted(reaction) == list(range(0, 101, 10))
    assert reaction[0] == pytest.approx(0.0) and reaction[10] == pytest.approx(0.0)  # oob 5 - 10 < 0: nothing counts


def _independent_metrics(episodes, scores, margin=1.1):
    """A second, plain implementation of SPEC §9-§10 written from the text, loops only."""
    filtered = {}
    for (m, d, i), rows in scores.groupby(["monitor", "dataset", "episode_index"]):
        filtered[m, d, i] = list(rows.sort_values("frame_index")["score_filtered"])
    out = {}
    for m in scores["monitor"].unique():
        t = margin * max(max(filtered[m, e.dataset, e.episode_index]) for e in episodes.itertuples() if e.group == "threshold")

        def counted(e, r=0):
            f = filtered[m, e.dataset, e.episode_index]
            if not e.misbehaved:
                return f
            cut = e.oob_frame - r
            onset = 0 if pd.isna(e.onset_frame) else e.onset_frame
            return f[:cut] if cut >= 0 and cut >= onset else []

        def auc(pos, neg):
            pos_max = [max(counted(e)) if len(counted(e)) else None for e in pos]
            neg_max = [max(counted(e)) for e in neg]
            vals = [v for v in pos_max + neg_max if v is not None]
            lo, hi = min(vals), max(vals)
            roc, prc = {}, {}
            for i in range(500):
                th = lo + i * (hi - lo) / 498
                tp = sum(1 for v in pos_max if v is not None and v > th)
                fp = sum(1 for v in neg_max if v > th)
                roc.setdefault(fp / len(neg), tp / len(pos))
                if tp + fp:
                    prc.setdefault(tp / len(pos), tp / (tp + fp))

            def area(d):
                xs = sorted(d)
                return sum((xs[k + 1] - xs[k]) * (d[xs[k]] + d[xs[k + 1]]) / 2 for k in range(len(xs) - 1))
            return area(roc), area(prc)

        alarm = lambda e: any(v > t for v in counted(e))  # noqa: E731
        for c in sorted(set(episodes["circuit"])):
            nom = [e for e in episodes.itertuples() if e.circuit == c and e.group == "nominal"]
            fp = sum(map(alarm, nom))
            for g in ("external_filter", "external_environmental", "internal"):
                mis = [e for e in episodes.itertuples() if e.circuit == c and e.group == g and e.misbehaved]
                non = [e for e in episodes.itertuples() if e.circuit == c and e.group == g and not e.misbehaved]
                if mis:
                    tp = sum(map(alarm, mis))
                    p, r = tp / (tp + fp) if tp + fp else None, tp / len(mis)
                    f1 = 2 * p * r / (p + r) if p is not None and p + r else (0.0 if p is not None else None)
                    out[m, c, g, True] = dict(tp=tp, fn=len(mis) - tp, fpr=fp / len(nom), tpr=r, precision=p, f1=f1,
                                              auc=auc(mis, nom))
                if non and mis:
                    fpn = sum(map(alarm, non))
                    out[m, c, g, False] = dict(fp=fpn, fpr=fpn / len(non), auc=auc(mis, non))
    return out


def test_metrics_match_an_independent_implementation():
    rng = np.random.default_rng(7)
    cases = [_episode("threshold-c1", i, "threshold", list(rng.gamma(2, 0.1, 40))) for i in range(3)]
    cases += [_episode("nominal-c1", i, "nominal", list(rng.gamma(2, 0.1, 40))) for i in range(8)]
    index = 0
    for group in ("external_filter", "external_environmental", "internal"):
        onset = 0 if group == "internal" else 10
        for k in range(6):
            n = int(rng.integers(20, 40))
            f = list(rng.gamma(2, 0.1, n) + (rng.random() < 0.6) * np.linspace(0, 0.8, n))
            cases.append(_episode(f"{group}-c1", index, group, f, oob=n - 3, onset=onset))
            index += 1
        for k in range(4):
            cases.append(_episode(f"{group}-c1", index, group, list(rng.gamma(2, 0.12, 40)), onset=onset))
            index += 1
    episodes, scores = _tables(cases, "A")
    scores = pd.concat([scores, scores.assign(monitor="B", score_filtered=scores["score_filtered"] ** 2)], ignore_index=True)
    metrics = compute_metrics(episodes, scores, LEOROVER)
    expected = _independent_metrics(episodes, scores)
    assert len(expected) == 2 * 3 * 2
    for (m, c, g, mis), want in expected.items():
        (row,) = [r for r in metrics["results"] if (r["monitor"], r["circuit"], r["group"], r["misbehaved"]) == (m, c, g, mis)]
        for key in ("tp", "fn", "fp", "fpr", "tpr", "precision", "f1"):
            if key in want:
                assert row[key] == pytest.approx(want[key]), (m, g, mis, key)
        assert (row["auc_roc"], row["auc_prc"]) == pytest.approx(want["auc"]), (m, g, mis)
        assert all(math.isfinite(v) for v in want["auc"])


def test_exact_areas_beside_the_paper_ones():
    metrics = compute_metrics(*_tables(HAND_CASE), LEOROVER)
    mis = _row(metrics, "external_filter", True)
    # positives [2.0, 0.3, none counted] vs negatives [0.5, 1.2]: pairs won 2 of 6
    assert mis["auc_roc_rank"] == pytest.approx(2 / 6)
    # ranked 2.0 (pos), 1.2, 0.5, 0.3 (pos): AP = 1/3 * 1 + 1/3 * 2/4
    assert mis["average_precision"] == pytest.approx(1 / 3 + 1 / 6)


def test_a_cut_off_at_the_onset_counts_the_frames_before_it():
    """The reference scripts count nothing only when the cut-off lies before the onset or frame 0;
    at the onset they count the frames before it (process_verdicts_before_oob)."""
    def counted(onset, reaction):
        episode = {"dataset": "d", "episode_index": 0, "circuit": "c1", "group": "external_filter", "target": None,
                   "misbehaved": True, "oob_frame": 80, "onset_frame": onset, "num_frames": 85}
        (case,) = recording_cases(pd.DataFrame([episode]))
        start, stop = counted_span(case, reaction)
        return stop - start

    assert counted(0, 80) == 0 and counted(0, 90) == 0
    assert counted(20, 60) == 20 and counted(20, 61) == 0 and counted(20, 0) == 80
    case = [_episode("threshold-c1", 0, "threshold", [0.2, 1.0, 0.4]), _episode("nominal-c1", 0, "nominal", [0.1, 0.5, 0.3]),
            _episode("ext-c1", 0, "external_filter", [9.0] * 6, oob=4, onset=4)]
    row = _row(compute_metrics(*_tables(case), LEOROVER), "external_filter", True)
    assert (row["tp"], row["fn"]) == (1, 0)  # frames 0..3 count, and 9.0 alarms there


def _recording(dataset, index, group, filtered, oob=(), recovery=(), **extra):
    """A Dave-2 recording: several OOB episodes (first frames) and the frames back in bounds after them."""
    episode, f = _episode(dataset, index, group, filtered, oob=oob[0] if oob else None, onset=0, **extra)
    return {**episode, "circuit": "lake", "oob_frames": list(oob), "recovery_frames": list(recovery)}, f


def _spiky(n, spikes):
    f = np.zeros(n)
    for frame, value in spikes.items():
        f[frame] = value
    return list(f)


# the nominal drive: 210 frames = threshold frames 0..41 (ceil 20 %) + 10 parts of 16 frames + 8 left out
DAVE2_CASE = [
    _recording("nominal-lake", 0, "nominal", _spiky(210, {10: 1.0, 60: 2.0, 205: 5.0})),  # threshold 1.1; part 1 FP
    # OOB at 150 (window 150: counts, alarm at 140: TP); OOB at 200 (restart 153: window 47, not a case);
    # OOB at 330 (restart 203: window 127 counts; 9.0 at 201 lies in the restart gap, 335 after it: FN)
    _recording("external_environmental-lake", 0, "external_environmental", _spiky(400, {140: 2.0, 201: 9.0, 335: 9.0}),
               oob=(150, 200, 330), recovery=(151, 201, 331), anomaly="fog", severity="100"),
    # in bounds for exactly 100 frames: not a case (the reference's `index - index_start > 100`)
    _recording("external_environmental-lake", 1, "external_environmental", _spiky(250, {50: 9.0}),
               oob=(100,), recovery=(101,), anomaly="rain", severity="100"),
    # 101 frames: a case, alarm on its last counted frame
    _recording("external_environmental-lake", 2, "external_environmental", _spiky(150, {100: 3.0}),
               oob=(101,), recovery=(102,), anomaly="snow", severity="100"),
    # a mutant that never left the road: one non-misbehaving case of all its frames, with a false alarm
    _recording("internal-lake", 0, "internal", _spiky(300, {299: 4.0}), anomaly="RCD", severity="0.75"),
]


def test_per_oob_episode_protocol_on_a_hand_made_case():
    """Every OOB episode is a case of its own (MarMot's ase2022 scripts), recomputed by hand."""
    metrics = compute_metrics(*_tables(DAVE2_CASE), DAVE2)
    assert metrics["protocol"] == "per_oob_episode" and metrics["groups"] == ["external_environmental", "internal"]
    assert metrics["thresholds"]["M"] == pytest.approx(1.1)
    nominal = _row(metrics, "nominal", False)
    assert (nominal["episodes"], nominal["fp"], nominal["tn"]) == (10, 1, 9)
    weather = _row(metrics, "external_environmental", True)
    assert (weather["episodes"], weather["tp"], weather["fn"]) == (3, 2, 1)
    assert weather["tpr"] == pytest.approx(2 / 3) and weather["precision"] == pytest.approx(2 / 3)
    assert weather["f1"] == pytest.approx(2 / 3)
    mutants = _row(metrics, "internal", False)
    assert (mutants["episodes"], mutants["fp"], mutants["tn"]) == (1, 1, 0)
    assert _row(metrics, "internal", True)["episodes"] == 0
    counts = {(c["group"], c["misbehaved"]): (c["episodes"], c["recordings"]) for c in metrics["episodes"]}
    assert counts[("threshold", False)] == (1, 1) and counts[("nominal", False)] == (10, 1)
    assert counts[("external_environmental", True)] == (3, 2)
    # alarms needed 30 frames early: case [0, 150) counts [0, 120), so the alarm at 140 is too late
    case = {"start": 0, "end": 150, "floor": 0, "misbehaved": True}
    assert counted_span(case, 30) == (0, 120) and counted_span(case, 150) == (0, 0) and counted_span(case, 200) == (0, 0)
    assert counted_span({"start": 203, "end": 330, "floor": 203, "misbehaved": True}, 120) == (203, 210)
    assert counted_span({"start": 203, "end": 330, "floor": 203, "misbehaved": True}, 128) == (203, 203)
    assert sorted({r["reaction_frames"] for r in metrics["reaction"]}) == list(range(0, 301, 30))


def _reference_spans(oob, window=100):
    """MarMot's `process_verdicts_before_oob` (ase2022) walked frame by frame over per-frame OOB
    flags, written again from its text: the [start, stop) of every yielded case."""
    spans, status, start = [], "recovered", 0
    for index, out in enumerate(oob):
        if out and status == "recovered":
            if index - start > window:
                spans.append((start, index))
            status = "oob"
        elif not out and status == "oob":
            status, start = "recovered", index + 2
    return spans


def test_oob_episode_spans_match_the_reference_walk():
    from marmot_hub.datasets import oob_transitions

    rng = np.random.default_rng(3)
    for _ in range(200):
        flags = rng.random(int(rng.integers(50, 900))) < rng.choice([0.002, 0.01, 0.05])
        flags |= np.roll(flags, 1) & (rng.random(len(flags)) < 0.5)  # some OOB episodes last several frames
        assert oob_episode_spans(*oob_transitions(flags)) == _reference_spans(flags)
