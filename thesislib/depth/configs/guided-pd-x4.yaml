# Net+PD* of Table 3.10 (thesis §3.4.6.2) at our scale: the shipped guided-x4 (Guided Inverse Net(3)) followed by
# NLHuber_7-L2 with K = 10 unrolled iterations, NOT trained (epochs: 0 = evaluate the untrained model only):
# the Table 3.3 setting of NLHuber_7 at K = 10 found for the unguided Net (lambda 300, eps 0.01, sigma/tau 100,
# sigma*tau*L^2 = 0.99, theta 1), with the regularisation weights of Eq. (3.31) from the guide only
# (w = exp(-|g(i + n) - g(i)|/sigma_g), sigma_g = 0.1 in intensity units; the network's weight head starts at
# zero, so its factor is 1). PD-Net* (training this end to end) is not run (CPU time).
# python -m thesislib.depth.guided train --config <this>; ... tables --rows "Net+PD*=<this>" --out data/results/guided-pd-x4.json
base: thesislib/depth/configs/guided-x4-data.yaml
init: guided-x4
model:
  name: GuidedInverseNet
  n_guide: 3
  guide_width: 16
pd:
  n_iter: 10
  variational:
    lam: 300.0
    eps: 0.01
    ratio: 100.0
    theta: 1.0
  sigma_c: 1.0
  sigma_g: 0.1
lr_net: 0
batch_size: 8
epochs: 0
patches_per_map: 4
patch_size: 128
val_size: 384
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/guided-pd-x4
