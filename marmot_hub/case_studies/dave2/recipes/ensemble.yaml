# Ensemble monitor members: Dave-2 retrained with other seeds and splits (the paper's Dave-2 zoo has 10).
smoke:
  members: 2
  augment_fraction: 0.6
  fit: {epochs: 1, patience: 1, lr: 0.0001, batch_size: 128}
quick:
  members: 3
  augment_fraction: 0.6
  fit: {epochs: 5, patience: 2, lr: 0.0001, batch_size: 128}
paper:
  members: 10
  augment_fraction: 0.6
  fit: {epochs: 50, patience: 10, plateau_patience: 4, lr: 0.0001, batch_size: 128}
