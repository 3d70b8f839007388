# Tables 3.1/3.2 at a REDUCED SCALE (python -m thesislib.depth.experiments tables ...).
# Budget of every row (the same for all 28 trained rows; Table 3.2's MSE row is the same
# config as Table 3.1's MSRCNN(5,d,r) row and is copied from it, as in the thesis):
#   3 epochs x 16 steps = 48 Adam steps of 8 patches of 64x64 (384 patches in all; the thesis
#   trains for hours on 750 maps x 4 patches of 128x128 per epoch), 16 feature maps instead of
#   64, validation on 192x192 centre crops of 5 rendered maps after every epoch, test on the
#   noisy Middlebury x4 inputs at full size (Art, Books, Moebius).
# Why: all 29 rows must finish in ~80 min of one shared CPU core at nice 5 (measured per step
# on one core: 0.02 s for ESPCNN(4) to 1.8 s for RED(30), width 16). At this budget the
# networks are far from converged, so the rows rank how fast each architecture/loss leaves the
# bicubic solution, not the converged errors of the thesis.
# local_mean 7 and the scaling of net-x4.yaml for every row (Huber eps converted from d/255),
# the same maps as net-x4.yaml; model/loss per row from thesislib.depth.experiments.
factor: 4
train:
- $HOME/.cache/thesislib/renders/v1/val/00005.npz
- $HOME/.cache/thesislib/renders/v1/val/00006.npz
- $HOME/.cache/thesislib/renders/v1/val/00007.npz
- $HOME/.cache/thesislib/renders/v1/val/00008.npz
- $HOME/.cache/thesislib/renders/v1/val/00009.npz
- $HOME/.cache/thesislib/renders/v1/val/00010.npz
- $HOME/.cache/thesislib/renders/v1/val/00011.npz
- $HOME/.cache/thesislib/renders/v1/val/00012.npz
- $HOME/.cache/thesislib/renders/v1/val/00013.npz
- $HOME/.cache/thesislib/renders/v1/val/00014.npz
- $HOME/.cache/thesislib/renders/v1/val/00015.npz
- $HOME/.cache/thesislib/renders/v1/val/00016.npz
- $HOME/.cache/thesislib/renders/v1/val/00017.npz
- $HOME/.cache/thesislib/renders/v1/val/00018.npz
- $HOME/.cache/thesislib/renders/v1/val/00019.npz
- $HOME/.cache/thesislib/renders/v1/val/00020.npz
- $HOME/.cache/thesislib/renders/v1/val/00021.npz
- $HOME/.cache/thesislib/renders/v1/val/00022.npz
- $HOME/.cache/thesislib/renders/v1/val/00023.npz
- $HOME/.cache/thesislib/renders/v1/val/00024.npz
- $HOME/.cache/thesislib/renders/v1/train/00000.npz
- $HOME/.cache/thesislib/renders/v1/train/00001.npz
- $HOME/.cache/thesislib/renders/v1/train/00002.npz
- $HOME/.cache/thesislib/renders/v1/train/00003.npz
- $HOME/.cache/thesislib/renders/v1/train/00004.npz
- $HOME/.cache/thesislib/renders/v1/train/00005.npz
- $HOME/.cache/thesislib/renders/v1/train/00006.npz
- $HOME/.cache/thesislib/renders/v1/train/00007.npz
- $HOME/.cache/thesislib/renders/v1/train/00008.npz
- $HOME/.cache/thesislib/renders/v1/train/00009.npz
- $HOME/.cache/thesislib/renders/v1/train/00010.npz
val:
- $HOME/.cache/thesislib/renders/v1/val/00000.npz
- $HOME/.cache/thesislib/renders/v1/val/00001.npz
- $HOME/.cache/thesislib/renders/v1/val/00002.npz
- $HOME/.cache/thesislib/renders/v1/val/00003.npz
- $HOME/.cache/thesislib/renders/v1/val/00004.npz
lr: 0.001
batch_size: 8
epochs: 3
patches_per_map: 16
patch_size: 64
seed: 0
degradations:
- method: bicubic
  noise: benchmark
  weight: 1.0
val_degradation:
  method: bicubic
  noise: benchmark
quantize: true
val_size: 192
val_metric: MAE
threads: 1
scaling:
  offset: 145.0
  scale: 25.0
  train_range:
  - 70.0
  - 220.0
max_steps_per_epoch: 16
width: 16
local_mean: 7
runs_dir: $HOME/.cache/thesislib/train/tables-3-1-3-2-s48
