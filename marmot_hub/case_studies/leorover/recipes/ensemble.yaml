# Ensemble monitor members: the driving model retrained with other seeds and splits (10 in the paper).
smoke:
  members: 2
  fit: {epochs: 1, patience: 1}
quick:
  members: 3
  fit: {epochs: 6, patience: 2, max_samples: 3000}
paper:
  members: 10
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
