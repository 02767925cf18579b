# SelfOracle autoencoders (SAE, DAE, CAE, VAE) on the YUV frame resized to 80x160, augmentation on 60% of samples.
# The CAE (full-resolution convolutions) is the slowest family to train here (~100 images/s).
smoke:
  kinds: [SAE, DAE, CAE, VAE]
  seeds: 1
  augment_fraction: 0.6
  fit: {epochs: 1, patience: 1, max_samples: 300}
quick:
  kinds: [SAE, DAE, CAE, VAE]
  seeds: 1
  augment_fraction: 0.6
  fit: {epochs: 3, patience: 2, max_samples: 1500}
paper:
  kinds: [SAE, DAE, CAE, VAE]
  seeds: 10
  augment_fraction: 0.6
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
