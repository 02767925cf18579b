# smoke: the smallest run of every stage (CI's Dave-2 benchmark).
# Training: the expert's laps of the lake track (both ways, from perturbed starts), centre, left and
# right cameras. Evaluation (the per-OOB-episode protocol): one nominal drive by the original model,
# whose first 20 % sets the thresholds and whose rest makes 10 nominal parts; the weather drives
# (rain, fog, snow at an intensity for the whole run, and the day/night cycle); one drive by each of
# ThirdEye's 18 mutants. No calibration: the paper's weather intensities are fixed.
training:
  circuits: [lake]
  episodes_per_circuit: 2
  laps: 0.15
  perturb_rate: 0.3
  start_lateral: 0.5
  start_heading: 0.05
evaluation:
  circuits: [lake]
  laps: 0.15
  start_lateral: 0.3
  start_heading: 0.03
  threshold: 0
  nominal: {lake: 1}
  nominal_laps: 0.5
  external_environmental:
    misbehaving: [fog:100, snow:100, rain:100, daynight]
  internal_per_config: 1
calibration:
  corruptions: []
  environmental: []
