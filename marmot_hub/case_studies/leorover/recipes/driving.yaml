# The original driving model `leorover-dnn` (LeoRoverNet, paper §4.1): Adam lr 0.001, loss 0.3/0.7,
# early stopping (the paper trained 100 epochs) and LR reduction on plateau.
smoke:
  fit: {epochs: 2, patience: 2}
quick:
  fit: {epochs: 12, patience: 3}
paper:
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
