# paper: the paper's sizes (13,325 training images in two training circuits)
training:
  circuits: [train-1, train-2]
  episodes_per_circuit: 15
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.15
  start_heading: 0.3
