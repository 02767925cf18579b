# smoke: the smallest run of every stage (CI's Dave-2 benchmark).
# Training: the expert's laps of the lake track (both ways, from perturbed starts), centre, left and
# right cameras. Evaluation (the per-OOB-episode protocol): one nominal drive by the original model,
# whose first 20 % sets the thresholds and whose rest makes 10 nominal parts; the weather drives
# (rain, fog, snow at an intensity for the whole run, and the day/night cycle); one drive by each of
# ThirdEye's 18 mutants. Calibration finds each weather kind's intensity at the original model's
# frontier (the weakest where it leaves the road in >= 80 % of the probe laps, the strongest where
# in <= 20 %) for fog, driven as fog:auto.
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
    misbehaving: [fog:100, snow:100, rain:100, daynight, fog:auto]
    non_misbehaving: [fog:auto]
  internal_per_config: 1
calibration:
  environmental: [fog]
  laps: 1
  steps: 1
  probe_laps: 0.15
