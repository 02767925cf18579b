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
# configuration (3 operators x 2 parameters per set). Outcomes decide the sets (see the report).
evaluation:
  circuits: [circuit-1, circuit-2]
  laps: 1.0
  threshold: 7
  nominal: {circuit-1: 30, circuit-2: 35}
  external_filter:
    repeats: 2
    misbehaving: {brightness: [3, 5], contrast: [1, 3], defocus_blur: [3, 5], fog: [3, 5], gaussian_blur: [3, 5],
                  gaussian_noise: [1, 3], impulse_noise: [3, 5], jpeg: [3, 5], pixelate: [3, 5], saturate: [3, 5],
                  shot_noise: [1, 3], spatter: [2, 3], speckle_noise: [1, 3]}
    non_misbehaving: {brightness: [2], contrast: [0], defocus_blur: [2], fog: [2], gaussian_blur: [2], gaussian_noise: [0],
                      impulse_noise: [2], jpeg: [2], pixelate: [2], saturate: [1], shot_noise: [0], spatter: [1],
                      speckle_noise: [0]}
  external_environmental:
    repeats: 1
    lead: 0.3
    misbehaving: ["cover_single_line:1.0:0.25:right", "cover_both_lines:1.0:0.25:left", "cover_both_lines:1.0:0.6:left",
                  "intersection:1.0:0.25:right", "fork:1.0:0.25:right", "fork:1.0:0.25:left", "darkening:1.0:0.25:left",
                  "obstacle:1.0:0.25:right", "flashlight:1.0:0.25:right"]
    non_misbehaving: ["flashlight:1.0:0.6:left", "flashlight:0.3:0.25:left", "cover_single_line:0.6:0.6:left",
                      "cover_single_line:0.3:0.25:left", "obstacle:0.6:0.6:right", "darkening:0.6:0.6:left",
                      "fork:0.3:0.6:left", "intersection:0.3:0.6:left", "cover_both_lines:0.3:0.6:right"]
  internal_per_config: 5
