# PI^BB cost normalisation exp(-h (J - Jmin) / (Jmax - Jmin)), h = c
defaults:
  - paper
  - _self_
c: 10.0
weighting: pibb
