# quick: the default demo, meaningful results in <= 15 min on 2 CPU cores
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 6
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
