# The original driving model `dave2` (Dave2Net): ThirdEye's recipe (tsigalko18/ase22 self_driving_car_train.py,
# config_my.py): MSE, Adam lr 1e-4, batch 128, validation 0.2, augmentation on 60 % of the samples.
smoke:
  augment_fraction: 0.6
  fit: {epochs: 1, patience: 1, lr: 0.0001, batch_size: 128}
quick:
  augment_fraction: 0.6
  fit: {epochs: 8, patience: 3, lr: 0.0001, batch_size: 128}
paper:
  augment_fraction: 0.6
  fit: {epochs: 50, patience: 10, plateau_patience: 4, lr: 0.0001, batch_size: 128}
