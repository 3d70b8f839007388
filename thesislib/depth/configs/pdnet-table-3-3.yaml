# Table 3.3 at CPU scale: the shipped net-x4 + variational post-processing (no training).
#   python -m thesislib.depth.pdnet table-3-3 --config thesislib/depth/configs/pdnet-table-3-3.yaml --out data/results/pdnet-table-3-3.json
# Hyper-parameters (lambda, step ratio sigma/tau with sigma*tau*L^2 = 0.99, Huber eps) by a grid
# search per model and K (thesislib.depth.pdnet.postprocess_grid) on the Net's own 5 validation
# maps (val/00000-00004 of the renders v1), 256^2 centre crops (the Net was selected on 384^2
# crops; 256^2 keeps the search at a few minutes of one core), benchmark noise, fixed seed.
# Test: noisy Middlebury x4 (Art, Books, Moebius, the Park/Ferstl input files).
# W = 1 (no weights: the Net has no weight head). Reduced from the thesis: NLTV_3
# instead of NLTV_3,5,7,9; NLHuber_7 only instead of NLHuber_3,5,7,9 (CPU time).
# TGV: alpha1 = 1, alpha0 = 2 fixed. theta = 1 for all.
weights: net-x4
val_config: thesislib/depth/configs/net-x4.yaml
val_size: 256
ks: [10, 20, 30, 100]
rows: [NLHuber7-L2, TV-L2, Huber-L2, TGV-L2, NLTV3-L2]
# Small grids (the machine's 2 cores were shared by ~10 jobs): sigma/tau = 100 (better than 10
# and 30 for every model in a first look, see the card of pdnet-x4), Huber eps 0.01 (0.25 px;
# 0.04 was worse for NLHuber_7); NLTV_7 dropped (as costly as NLHuber_7, no time left).
grid:
  NLHuber7-L2: {lam: [100.0, 300.0], ratio: [100.0], eps: [0.01]}
  TV-L2: {lam: [1.0, 2.0, 3.0, 5.0, 10.0], ratio: [100.0]}
  Huber-L2: {lam: [1.0, 2.0, 3.0, 5.0, 10.0], ratio: [100.0], eps: [0.01]}
  TGV-L2: {lam: [2.0, 3.0, 5.0, 10.0], ratio: [100.0]}
  NLTV3-L2: {lam: [3.0, 10.0, 30.0], ratio: [100.0]}
