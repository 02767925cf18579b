# ThirdEye's 18 DeepCrime mutants of Dave-2 (regularisation, activation, dropout rate, labels, loss)
# need their operators first; until then no mutants are trained for this case study.
smoke:
  models_per_config: 1
  misbehaving: []
  non_misbehaving: []
  mcdropout: false
quick:
  models_per_config: 1
  misbehaving: []
  non_misbehaving: []
  mcdropout: false
paper:
  models_per_config: 1
  misbehaving: []
  non_misbehaving: []
  mcdropout: false
