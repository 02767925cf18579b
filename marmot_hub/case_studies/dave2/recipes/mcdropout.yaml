# MC Dropout monitor model: ThirdEye's Dave-2 with dropout 0.05 after every hidden layer (ReLU), 16 passes.
# smoke samples 4 passes: it checks the pipeline (CI), and MC Dropout is the costliest monitor to score.
smoke:
  dropout: 0.05
  passes: 4
  augment_fraction: 0.6
  fit: {epochs: 1, patience: 1, lr: 0.0001, batch_size: 128}
quick:
  dropout: 0.05
  augment_fraction: 0.6
  fit: {epochs: 5, patience: 2, lr: 0.0001, batch_size: 128}
paper:
  dropout: 0.05
  augment_fraction: 0.6
  fit: {epochs: 50, patience: 10, plateau_patience: 4, lr: 0.0001, batch_size: 128}
