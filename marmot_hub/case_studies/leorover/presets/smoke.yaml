# smoke: the whole pipeline in a few minutes (tests and CI)
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 2
  laps: 0.5
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
# Calibration of two kinds on one placement, with one probe lap per intensity: the stage runs, cheaply.
calibration:
  laps: 1
  steps: 1
  probe_laps: 0.5
  corruptions: [contrast]
  environmental: [cover_both_lines]
  placements: [curve]
# Evaluation drives (paper §4.2), a handful of each group; each episode is filed by its outcome.
evaluation:
  circuits: [circuit-1, circuit-2]
  laps: 0.5
  threshold: 2
  nominal: {circuit-1: 1, circuit-2: 1}
  external_filter:
    repeats: 1
    misbehaving: {contrast: [3, auto]}
    non_misbehaving: {fog: [2]}
  external_environmental:
    repeats: 1
    lead: 0.3
    misbehaving: ["cover_both_lines:1.0:0.25:left"]
    non_misbehaving: ["flashlight:0.3:0.6:left"]
  internal_per_config: 1
