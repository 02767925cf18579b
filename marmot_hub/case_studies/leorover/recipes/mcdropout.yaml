# MC Dropout monitor model: dropout 0.1 between all layers, 16 stochastic passes at inference.
# smoke samples 4 passes: it checks the pipeline (CI), and MC Dropout is the costliest monitor to score.
# Dropout after every convolution makes these ~3x slower to train than the driving model.
smoke:
  dropout: 0.1
  passes: 4
  fit: {epochs: 1, patience: 1}
quick:
  dropout: 0.1
  fit: {epochs: 5, patience: 2, max_samples: 3000}
paper:
  dropout: 0.1
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
