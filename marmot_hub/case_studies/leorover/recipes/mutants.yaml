# DeepCrime mutants (paper §4.2): HLR (learning rate), TAN (flip a fraction of the mask pixels of
# every training input), TCL (random labels for a fraction of samples). Each configuration gets
# `models_per_config` seeds (its Ensemble) and, with `mcdropout`, an MC-dropout counterpart.
#
# The paper's parameters (HLR 0.0001 / 0.01, TAN 0.15 / 0.25, TCL 0.15 / 0.2) do not make our
# models fail, except HLR 0.01 in some seeds: the simulated lane-keeping task is easy enough that a mutant
# either learns it or collapses (docs/mutants.md has the tables). The misbehaving set therefore
# uses parameters that do fail in closed loop (HLR 0.01 / 0.02, TAN 0.45 / 0.48, TCL 0.6 / 0.7),
# and the paper's own parameters, which drive, make the non-misbehaving set.
smoke:
  models_per_config: 2
  misbehaving:
    - {operator: HLR, parameter: 0.02}
    - {operator: TAN, parameter: 0.45}
    - {operator: TCL, parameter: 0.7}
  non_misbehaving:
    - {operator: TCL, parameter: 0.2}
  mcdropout: true
  fit: {epochs: 1, patience: 1}
quick:
  models_per_config: 2
  misbehaving:
    - {operator: HLR, parameter: 0.02}
    - {operator: TAN, parameter: 0.45}
    - {operator: TCL, parameter: 0.7}
  non_misbehaving:
    - {operator: HLR, parameter: 0.0001}
    - {operator: TAN, parameter: 0.25}
    - {operator: TCL, parameter: 0.2}
  mcdropout: true
  fit: {epochs: 5, patience: 2, max_samples: 3000}
paper:
  models_per_config: 10
  misbehaving:
    - {operator: HLR, parameter: 0.01}
    - {operator: HLR, parameter: 0.02}
    - {operator: TAN, parameter: 0.45}
    - {operator: TAN, parameter: 0.48}
    - {operator: TCL, parameter: 0.6}
    - {operator: TCL, parameter: 0.7}
  non_misbehaving:
    - {operator: HLR, parameter: 0.0001}
    - {operator: HLR, parameter: 0.0005}
    - {operator: TAN, parameter: 0.15}
    - {operator: TAN, parameter: 0.25}
    - {operator: TCL, parameter: 0.15}
    - {operator: TCL, parameter: 0.2}
  mcdropout: true
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
