# paper: the paper's sizes (13,325 training images in two training circuits)
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 15
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
# Evaluation drives: the paper's counts (SPEC §11). Per circuit: nominal 30 + 7 threshold laps of
# circuit-1 / 35; external filter 13 kinds x 2 severities x 2 aimed at misbehaving, 13 x 1 x 2 at
# non-misbehaving (the paper's severities); environmental 9 + 9; internal 5 drives per mutant
# configuration (6 searched operators, one configuration per set). Outcomes decide the sets (see
# the report). Beside the paper's severities, every corruption is also driven at its calibrated
# intensity (`auto`), and every environmental kind where calibration placed it.
calibration:
  laps: 10
  steps: 4
  probe_laps: 0.5
evaluation:
  circuits: [circuit-1, circuit-2]
  laps: 1.0
  misbehaving_laps: 2.0  # drives aimed at the misbehaving set: until their OOB, at most two laps
  threshold: 7
  nominal: {circuit-1: 30, circuit-2: 35}
  external_filter:
    repeats: 2
    misbehaving: {brightness: [3, 5, auto], contrast: [1, 3, auto], defocus_blur: [3, 5, auto], fog: [3, 5, auto], gaussian_blur: [3, 5, auto],
                  gaussian_noise: [1, 3, auto], impulse_noise: [3, 5, auto], jpeg: [3, 5, auto], pixelate: [3, 5, auto], saturate: [3, 5, auto],
                  shot_noise: [1, 3, auto], spatter: [2, 3, auto], speckle_noise: [1, 3, auto]}
    non_misbehaving: {brightness: [2, auto], contrast: [0, auto], defocus_blur: [2, auto], fog: [2, auto], gaussian_blur: [2, auto], gaussian_noise: [0, auto],
                      impulse_noise: [2, auto], jpeg: [2, auto], pixelate: [2, auto], saturate: [1, auto], shot_noise: [0, auto], spatter: [1, auto],
                      speckle_noise: [0, auto]}
  external_environmental:
    repeats: 1
    lead: 0.3
    misbehaving: ["cover_single_line:1.0:0.25:right", "cover_both_lines:1.0:0.25:left", "cover_both_lines:1.0:0.6:left",
                  "intersection:1.0:0.25:right", "fork:1.0:0.25:right", "fork:1.0:0.25:left", "darkening:1.0:0.25:left",
                  "obstacle:1.0:0.25:right", "flashlight:1.0:0.25:right", "cover_single_line:auto", "cover_both_lines:auto",
                  "flashlight:auto", "fork:auto", "intersection:auto", "darkening:auto", "obstacle:auto"]
    non_misbehaving: ["flashlight:1.0:0.6:left", "flashlight:0.3:0.25:left", "cover_single_line:0.6:0.6:left",
                      "cover_single_line:0.3:0.25:left", "obstacle:0.6:0.6:right", "darkening:0.6:0.6:left",
                      "fork:0.3:0.6:left", "intersection:0.3:0.6:left", "cover_both_lines:0.3:0.6:right", "cover_single_line:auto",
                      "cover_both_lines:auto", "flashlight:auto", "fork:auto", "intersection:auto", "darkening:auto", "obstacle:auto"]
  internal_per_config: 5
