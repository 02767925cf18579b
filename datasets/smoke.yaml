# smoke: the whole pipeline in a few minutes (tests and CI)
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 2
  laps: 0.5
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
