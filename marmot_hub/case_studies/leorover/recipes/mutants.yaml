# DeepCrime mutants (paper §4.2): HLR (learning rate), TAN (flip a fraction of the mask pixels of
# every training input), TCL (random labels for a fraction of samples), TUD (drop sharp-turn
# samples), TRD (drop samples), HNE (fewer epochs). Each configuration gets `models_per_config`
# seeds (its Ensemble) and, with `mcdropout`, an MC-dropout counterpart.
#
# The paper's parameters (HLR 0.0001 / 0.01, TAN 0.15 / 0.25, TCL 0.15 / 0.2) do not make our
# models fail, except HLR 0.01 in some seeds, and hand-picked stronger ones collapse the model
# (docs/mutants.md). smoke keeps explicit parameters (and searches TCL with one lap per model).
smoke:
  models_per_config: 2
  search: {laps: 1, steps: 0}
  misbehaving:
    - {operator: TCL, parameter: auto}
    - {operator: HLR, parameter: 0.02}
    - {operator: TAN, parameter: 0.45}
    - {operator: TCL, parameter: 0.7}
  non_misbehaving:
    - {operator: TCL, parameter: 0.2}
  mcdropout: true
  fit: {epochs: 1, patience: 1}
# quick and paper search the parameters (`marmot mutate`, DeepCrime's bisection for the weakest
# killed configuration): `auto` takes the weakest killed one into the misbehaving set and the
# strongest probed one that was not killed into the non-misbehaving set. The search's range per
# operator is in training/mutations.py; each configuration it probes trains `models_per_config` seeds.
# quick searches three operators; HNE and TUD are not killable at quick's training budget (HNE 1
# epoch and TUD 0.99 drove 8 of 8 probe laps), paper searches all six.
quick:
  models_per_config: 2
  search: {laps: 2, steps: 3}
  misbehaving:
    - {operator: TAN, parameter: auto}
    - {operator: TCL, parameter: auto}
    - {operator: TRD, parameter: auto}
  non_misbehaving:
    - {operator: TAN, parameter: auto}
    - {operator: TCL, parameter: auto}
    - {operator: TRD, parameter: auto}
  mcdropout: true
  fit: {epochs: 5, patience: 2, max_samples: 3000}
paper:
  models_per_config: 10
  search: {laps: 2, steps: 4}
  misbehaving: [{operator: HLR, parameter: auto}, {operator: TAN, parameter: auto}, {operator: TCL, parameter: auto},
                {operator: TUD, parameter: auto}, {operator: TRD, parameter: auto}, {operator: HNE, parameter: auto}]
  non_misbehaving: [{operator: HLR, parameter: auto}, {operator: TAN, parameter: auto}, {operator: TCL, parameter: auto},
                    {operator: TUD, parameter: auto}, {operator: TRD, parameter: auto}, {operator: HNE, parameter: auto}]
  mcdropout: true
  fit: {epochs: 100, patience: 10, plateau_patience: 4}
