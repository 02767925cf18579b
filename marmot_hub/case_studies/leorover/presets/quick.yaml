# quick: the default demo, meaningful results in <= 15 min on 2 CPU cores
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 6
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
# Evaluation drives (paper §4.2), fewer than the paper's so that the whole demo fits in 15 min.
# Of the paper's corruption severities only contrast makes our driving model leave the road
# (contrast 3 on circuit-1; 4 and 5 on both circuits): contrast 5 is added to the drives aimed at
# the misbehaving set so that both circuits can fill that cell. Environmental anomalies at the
# sharp curve a quarter lap in tend to make the model fail, on the straight at 0.6 less so.
evaluation:
  circuits: [circuit-1, circuit-2]
  laps: 1.0
  threshold: 3
  nominal: {circuit-1: 3, circuit-2: 3}
  external_filter:
    repeats: 1
    misbehaving: {contrast: [3, 5], fog: [5], pixelate: [5], gaussian_noise: [3]}
    non_misbehaving: {brightness: [2], jpeg: [2]}
  external_environmental:
    repeats: 1
    lead: 0.3
    misbehaving: ["cover_both_lines:1.0:0.25:left", "intersection:1.0:0.25:right", "fork:1.0:0.25:right",
                  "darkening:1.0:0.25:left"]
    non_misbehaving: ["flashlight:1.0:0.6:left", "cover_single_line:0.6:0.6:left", "obstacle:0.6:0.6:right"]
  internal_per_config: 1
