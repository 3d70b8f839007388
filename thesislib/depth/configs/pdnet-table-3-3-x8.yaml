# The NLHuber_7-L2 post-processing setting for the x8 Net (Table 3.3's search, K = 10 only; as
# pdnet-table-3-3-x2.yaml): net-x8 + K = 10 unrolled iterations (no training), hyper-parameters by grid search on
# the Net's 5 validation renders (256^2 centre crops, benchmark noise, fixed seed), W = 1. Its selection is the
# starting point (epoch 0 = Net+PD) of pdnet-x8.yaml, the x8 rows of Table 3.7.
#   python -m thesislib.depth.pdnet table-3-3 --config thesislib/depth/configs/pdnet-table-3-3-x8.yaml --out data/results/pdnet-table-3-3-x8.json
weights: net-x8
val_config: thesislib/depth/configs/net-x8.yaml
val_size: 256
ks: [10]
rows: [NLHuber7-L2]
grid:
  NLHuber7-L2: {lam: [30.0, 100.0, 300.0, 1000.0], ratio: [100.0], eps: [0.01]}
