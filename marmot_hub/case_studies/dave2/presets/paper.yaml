# paper: the paper's counts (MarMot §4.3 with ThirdEye's recordings).
# Training: the expert's laps of the lake track (both ways, from perturbed starts), centre, left and
# right cameras. Evaluation (the per-OOB-episode protocol): one nominal drive by the original model,
# whose first 20 % sets the thresholds and whose rest makes 10 nominal parts; the weather drives
# (rain, fog, snow at an intensity for the whole run, and the day/night cycle); one drive by each of
# ThirdEye's 18 mutants. Calibration finds each weather kind's intensity at the original model's
# frontier (the weakest where it leaves the road in >= 80 % of the probe laps, the strongest where
# in <= 20 %), for the report: the drives are the paper's 31.
training:
  circuits: [lake]
  episodes_per_circuit: 16
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.5
  start_heading: 0.05
evaluation:
  circuits: [lake]
  laps: 1.0
  start_lateral: 0.3
  start_heading: 0.03
  threshold: 0
  nominal: {lake: 1}
  nominal_laps: 8.0
  external_environmental:
    misbehaving: [rain:10, rain:20, rain:30, rain:40, rain:50, rain:60, rain:70, rain:80, rain:90, rain:100, fog:10, fog:20, fog:30, fog:40, fog:50, fog:60, fog:70, fog:80, fog:90, fog:100, snow:10, snow:20, snow:30, snow:40, snow:50, snow:60, snow:70, snow:80, snow:90, snow:100, daynight]
  internal_per_config: 1
calibration:
  environmental: [rain, fog, snow]
  laps: 10
  steps: 4
  probe_laps: 1.0
