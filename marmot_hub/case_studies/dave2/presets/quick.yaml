# quick: every stage at a size that runs in under 25 minutes on 2 cores.
# Training: the expert's laps of the lake track (both ways, from perturbed starts), centre, left and
# right cameras. Evaluation (the per-OOB-episode protocol): one nominal drive by the original model,
# whose first 20 % sets the thresholds and whose rest makes 10 nominal parts; the weather drives
# (rain, fog, snow at an intensity for the whole run, and the day/night cycle; a lap each where aimed
# at the misbehaving set, half a lap, the probes' exposure, where aimed at the other); one half-lap
# drive by each of ThirdEye's 18 mutants. Calibration finds each weather kind's intensity at the
# original model's frontier (the weakest where it leaves the road in >= 80 % of the probe laps, the
# strongest where in <= 20 %): `kind:auto` drives beside the paper's fixed intensities.
training:
  circuits: [lake]
  episodes_per_circuit: 4
  laps: 0.5
  perturb_rate: 0.3
  start_lateral: 0.5
  start_heading: 0.05
evaluation:
  circuits: [lake]
  laps: 0.5
  start_lateral: 0.3
  start_heading: 0.03
  threshold: 0
  nominal: {lake: 1}
  nominal_laps: 2.0
  misbehaving_laps: 1.0  # weather drives aimed at the misbehaving set: one lap, as ThirdEye ran (MAX_LAPS = 1)
  internal_laps: 0.5  # the mutants' drives, whatever their aim: half a lap, for time
  external_environmental:
    misbehaving: [rain:50, rain:100, fog:50, fog:100, snow:50, snow:100, daynight, rain:auto, fog:auto, snow:auto]
    non_misbehaving: [rain:auto, fog:auto, snow:auto]
  internal_per_config: 1
calibration:
  environmental: [rain, fog, snow]
  laps: 3
  steps: 2
  probe_laps: 0.5
