# The 18 DeepCrime mutants of Dave-2 that ThirdEye drove (tsigalko18/ase22 README,
# udacity_<operator>_mutated0_MP_<parameters>): RAW add_weights_regularisation (Keras layer 3),
# ACH change_activation_function (layer 4), RCD change_dropout_rate (layer 6; 1.0 is no dropout, as Keras 2.2 has it),
# TCL change_label (regression form: Gaussian label noise, std(y) x 12.5 % / 25 %), LCH
# change_loss_function. The paper drives each for one lap as an internal anomaly and files the drive by
# what happened, so all 18 are listed as aimed at the misbehaving set. Each gets ThirdEye's recipe.
# The paper preset trains 10 seeds and an MC-dropout twin of each, as MarMot's reference did for the
# Ensemble and MC Dropout monitors of a mutant's drive (ase2022_verdicts_dataset_multi.py). Smoke and
# quick train one seed and no twin; quick then trains, after the evaluation drives, 3 seeds (as its
# original's ensemble has 3 members) and the twin of each configuration whose drive left the road
# (`companion_seeds`), so those two monitors watch every drive with a case; smoke, whose 19 mutant
# drives all leave the road, leaves them unscored there (time).
# Beside them, the mutant search (`marmot mutate`, DeepCrime's bisection for the weakest killed
# configuration, frontier/mutants.py) over the DeepCrime operators of inadequate training data and
# training that fit Dave-2's input: TRD (drop training data), HNE (fewer epochs), and at paper scale
# TUD (drop sharp-turn samples) and HLR (learning rate). Its weakest killed configuration is aimed at
# the misbehaving set, its strongest spared one at the non-misbehaving set; smoke searches TRD at
# its strongest only (one lap a side can kill nothing: it exercises the stage).
smoke:
  search: {laps: 1, steps: 0}
  models_per_config: 1
  misbehaving:
    - {operator: RAW, parameter: l1}
    - {operator: RAW, parameter: l1_l2}
    - {operator: RAW, parameter: l2}
    - {operator: ACH, parameter: exponential}
    - {operator: ACH, parameter: hard_sigmoid}
    - {operator: ACH, parameter: relu}
    - {operator: ACH, parameter: selu}
    - {operator: ACH, parameter: sigmoid}
    - {operator: ACH, parameter: softmax}
    - {operator: ACH, parameter: softsign}
    - {operator: ACH, parameter: tanh}
    - {operator: RCD, parameter: 0.125}
    - {operator: RCD, parameter: 0.25}
    - {operator: RCD, parameter: 0.75}
    - {operator: RCD, parameter: 1.0}
    - {operator: TCL, parameter: 0.125}
    - {operator: TCL, parameter: 0.25}
    - {operator: LCH, parameter: mae}
    - {operator: TRD, parameter: auto}
  non_misbehaving:
    - {operator: TRD, parameter: auto}
  mcdropout: false
  augment_fraction: 0.6
  fit: {epochs: 1, patience: 1, lr: 0.0001, batch_size: 128, max_samples: 300}
quick:
  search: {laps: 4, steps: 2}
  models_per_config: 1
  misbehaving:
    - {operator: RAW, parameter: l1}
    - {operator: RAW, parameter: l1_l2}
    - {operator: RAW, parameter: l2}
    - {operator: ACH, parameter: exponential}
    - {operator: ACH, parameter: hard_sigmoid}
    - {operator: ACH, parameter: relu}
    - {operator: ACH, parameter: selu}
    - {operator: ACH, parameter: sigmoid}
    - {operator: ACH, parameter: softmax}
    - {operator: ACH, parameter: softsign}
    - {operator: ACH, parameter: tanh}
    - {operator: RCD, parameter: 0.125}
    - {operator: RCD, parameter: 0.25}
    - {operator: RCD, parameter: 0.75}
    - {operator: RCD, parameter: 1.0}
    - {operator: TCL, parameter: 0.125}
    - {operator: TCL, parameter: 0.25}
    - {operator: LCH, parameter: mae}
    - {operator: HNE, parameter: auto}
    - {operator: TRD, parameter: auto}
  non_misbehaving:
    - {operator: HNE, parameter: auto}
    - {operator: TRD, parameter: auto}
  mcdropout: false
  companion_seeds: 3
  augment_fraction: 0.6
  fit: {epochs: 5, patience: 2, lr: 0.0001, batch_size: 128}
paper:
  search: {laps: 2, steps: 4}
  models_per_config: 10
  misbehaving:
    - {operator: RAW, parameter: l1}
    - {operator: RAW, parameter: l1_l2}
    - {operator: RAW, parameter: l2}
    - {operator: ACH, parameter: exponential}
    - {operator: ACH, parameter: hard_sigmoid}
    - {operator: ACH, parameter: relu}
    - {operator: ACH, parameter: selu}
    - {operator: ACH, parameter: sigmoid}
    - {operator: ACH, parameter: softmax}
    - {operator: ACH, parameter: softsign}
    - {operator: ACH, parameter: tanh}
    - {operator: RCD, parameter: 0.125}
    - {operator: RCD, parameter: 0.25}
    - {operator: RCD, parameter: 0.75}
    - {operator: RCD, parameter: 1.0}
    - {operator: TCL, parameter: 0.125}
    - {operator: TCL, parameter: 0.25}
    - {operator: LCH, parameter: mae}
    - {operator: HLR, parameter: auto}
    - {operator: TUD, parameter: auto}
    - {operator: TRD, parameter: auto}
    - {operator: HNE, parameter: auto}
  non_misbehaving:
    - {operator: HLR, parameter: auto}
    - {operator: TUD, parameter: auto}
    - {operator: TRD, parameter: auto}
    - {operator: HNE, parameter: auto}
  mcdropout: true
  augment_fraction: 0.6
  fit: {epochs: 50, patience: 10, plateau_patience: 4, lr: 0.0001, batch_size: 128}
