# The MarMot paper's Dave-2 tables (its §5, tables "Dave-2 evaluation results" and "Dave-2 evaluation
# AUC results"; SelfOracle: the mean of 10 autoencoders of each kind). The report prints them beside
# the run's own numbers. A column is <group>/<metrics.json results field> of the misbehaving row
# (nominal: the nominal row).
- title: Dave-2 evaluation results (10 % threshold margin)
  columns: [nominal/fpr, external_environmental/tpr, external_environmental/precision, external_environmental/f1,
            internal/tpr, internal/precision, internal/f1]
  rows:
    MR1: [0.10, 0.34, 0.96, 0.50, 0.64, 0.99, 0.78]
    MR2: [0.20, 0.17, 0.85, 0.28, 0.88, 0.99, 0.93]
    MR3: [0.00, 0.34, 1.00, 0.51, 0.64, 1.00, 0.78]
    MR4: [0.10, 0.00, 0.00, 0.00, 0.51, 0.99, 0.67]
    MR5: [0.20, 0.54, 0.95, 0.69, 0.43, 0.97, 0.60]
    SelfOracle-CAE: [0.00, 0.18, 1.00, 0.29, 0.48, 1.00, 0.63]
    SelfOracle-DAE: [0.00, 0.40, 1.00, 0.57, 0.07, 1.00, 0.13]
    SelfOracle-SAE: [0.00, 0.43, 1.00, 0.60, 0.07, 1.00, 0.13]
    SelfOracle-VAE: [0.17, 1.00, 0.98, 0.99, 0.79, 0.99, 0.88]
    Ensemble: [0.00, 0.26, 1.00, 0.41, 0.22, 1.00, 0.36]
    MCDropout: [0.20, 0.17, 0.85, 0.28, 0.46, 0.98, 0.63]
- title: Dave-2 evaluation AUC results (paper method)
  columns: [external_environmental/auc_prc, external_environmental/auc_roc, internal/auc_prc, internal/auc_roc]
  rows:
    MR1: [0.915, 0.742, 0.964, 0.531]
    MR2: [0.864, 0.522, 0.985, 0.938]
    MR3: [0.915, 0.740, 0.964, 0.531]
    MR4: [0.677, 0.055, 0.959, 0.585]
    MR5: [0.909, 0.753, 0.953, 0.544]
    SelfOracle-CAE: [0.855, 0.465, 0.968, 0.699]
    SelfOracle-DAE: [0.909, 0.649, 0.920, 0.294]
    SelfOracle-SAE: [0.910, 0.657, 0.917, 0.310]
    SelfOracle-VAE: [0.984, 0.900, 0.982, 0.884]
    Ensemble: [0.914, 0.732, 0.938, 0.419]
    MCDropout: [0.823, 0.517, 0.955, 0.608]
