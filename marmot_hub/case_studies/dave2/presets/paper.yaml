# paper: the expert's training laps of the lake track (both ways, from perturbed starts), centre, left
# and right cameras. The evaluation recordings of this case study (per-OOB-episode protocol) are
# not built yet: `marmot record` and `marmot train` work, `marmot benchmark` says so and stops.
training:
  circuits: [lake]
  episodes_per_circuit: 16
  laps: 1.0
  perturb_rate: 0.3
  start_lateral: 0.5
  start_heading: 0.05
evaluation:
  circuits: [lake]
  nominal: {lake: 1}
