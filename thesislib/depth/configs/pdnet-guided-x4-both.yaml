# PD-Net* "Both" (Table 3.5 strategy Both; NOT shipped, its row is in data/results/guided-pdnet-x4.json):
# the first run of pdnet-guided-x4, which also trained log(lambda, sigma, tau, theta). Stopped after 9 epochs:
# on the validation renders it kept improving (MAE 1.255 -> 1.059), but the learned steps (sigma*tau*L^2 ~ 5,
# lambda 300 -> ~30: a fixed-depth layer, no longer a convergent solver) made the layer depend on the
# statistics of the weights W; on the Middlebury photographs, whose guide weights are low on all the texture,
# it is far worse than Net+PD* (see the card pdnet-guided-x4.md). The shipped pdnet-guided-x4 keeps the
# variational parameters at their convergent start (lr_var 0, Table 3.5 "Net only").
# PD-Net* of Table 3.10 (thesis §3.4.6.2) at our scale, the shipped pdnet-guided-x4: the shipped guided-x4
# (Guided Inverse Net(3)) + NLHuber_7-L2 with K = 10 unrolled iterations and the regularisation weights of
# Eq. (3.31) from the network's weight head AND the guide, trained END TO END (Table 3.5 strategy "Both":
# every network parameter and log(lambda, sigma, tau, theta)).
# python -m thesislib.depth.guided train --config <this>; all steps: pdnet-guided-x4.sh.
# Epoch 0 is Net+PD* (guided-pd-x4.yaml: same model, same start) up to the weight head's bias: the Table 3.3
# setting of NLHuber_7 at K = 10 (lambda 300, eps 0.01, sigma/tau 100 with sigma*tau*L^2 = 0.99, theta 1),
# guide weights w = exp(-|g(i + n) - g(i)|/sigma_g) with sigma_g = 0.1, times exp(-|f_r|) of the weight head,
# whose kernel starts at 0 and bias at head_bias = 0.001 (factor e^-0.001 = 0.999): at f_r = 0 autograd's
# derivative of |f_r| is 0, and a head started at exactly 0 never trains (the shipped pdnet-x4's did not).
# Strategy and K as the shipped unguided pdnet-x4 (pdnet-x4-both.yaml): "Both" was the best of Table 3.5 in
# the thesis and ours; K = 10 because the start is the K = 10 Table 3.3 setting, because Net+PD* (the row this
# must beat) was measured at K = 10, and because a K = 30 step costs ~3x more CPU on one shared core.
# Learning rates as pdnet-x4: pre-trained network (depth part, guidance network, fusion) 1e-4, the new weight
# head 1e-3, the variational log-parameters 1e-2 (the thesis gives none).
# Data as guided-x4 (80 renders with their intensity images, the Net's degradations and Huber loss), 4 random
# 128^2 patches per map per epoch, batch 8 (40 steps per epoch); selection by the lowest validation MAE on
# 384^2 centre crops of the 5 validation renders (epoch 0 = Net+PD* competes).
# epochs: an upper bound; every random draw is a function of (seed, epoch, index), so "epochs: <epochs run>"
# reproduces a stopped run exactly.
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
  head_bias: 0.001
lr_net: 1.0e-4
lr_new: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 9
patches_per_map: 4
patch_size: 128
val_size: 384
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-guided-x4-both
