# quick: the default demo, meaningful results in <= 20 min on 2 CPU cores (calibration and mutant search included)
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 6
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
# Anomaly intensities are calibrated (`marmot calibrate`, paper §4.2: the rover's were chosen by
# trying them): `auto` takes, per circuit, the weakest intensity that made the original model leave
# the road in >= 80 % of the probe laps (misbehaving) or the strongest probed where it did in <= 20 %
# (non-misbehaving); a kind calibration found no such intensity for is not driven. Environmental
# kinds are calibrated on the circuit's sharpest curve and its straightest stretch, on each side of
# the road where the kind has one; `kind:auto` takes the first placement (curve, then straight;
# left, then right) that found one.
calibration:
  laps: 3
  steps: 2
  probe_laps: 0.5
evaluation:
  circuits: [circuit-1, circuit-2]
  laps: 1.0
  # The paper drove its anomaly recordings until the out-of-bounds: a drive aimed at the misbehaving
  # set goes on for up to two laps and ends at its OOB (the others drive one lap).
  misbehaving_laps: 2.0
  threshold: 3
  nominal: {circuit-1: 3, circuit-2: 3}
  external_filter:
    repeats: 1
    misbehaving: {gaussian_noise: [auto], shot_noise: [auto], impulse_noise: [auto], defocus_blur: [auto], fog: [auto],
                  brightness: [auto], contrast: [auto], pixelate: [auto], jpeg: [auto], speckle_noise: [auto],
                  gaussian_blur: [auto], spatter: [auto], saturate: [auto]}
    non_misbehaving: {gaussian_noise: [auto], contrast: [auto], pixelate: [auto], fog: [auto]}
  external_environmental:
    repeats: 1
    lead: 0.3
    misbehaving: ["cover_single_line:auto", "cover_both_lines:auto", "flashlight:auto", "fork:auto", "intersection:auto",
                  "darkening:auto", "obstacle:auto"]
    non_misbehaving: ["flashlight:auto:straight", "cover_single_line:auto:straight", "obstacle:auto:straight"]
  # Each of a configuration's two seed models drives once per circuit: whether a mutant leaves the road
  # depends on its seed (of TCL 0.388's two models one left in 8 of 8 laps, the other in none).
  internal_per_config: 2
