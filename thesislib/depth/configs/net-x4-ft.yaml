# MSRCNN(5,d,r) x4 fine-tuned (issue 11): the shipped net-x4 (net-x4.yaml: 31 renders, 30 epochs at
# lr 1e-3) continued on all 80 training renders of guided-x4-data.yaml (val/00005-00024 and
# train/00000-00059), same network, degradations, loss, scaling and validation maps
# (val/00000-00004, 384^2 centre crops), Adam at lr 3e-4 (constant), 80 steps per epoch of batch 16.
# python -m thesislib.depth.train --config <this>; all steps: net-x4-ft.sh.
# epochs: an upper bound (every random draw is a function of seed, epoch and index, so
# "epochs: <epochs run>" reproduces a stopped run exactly).
model: {name: MSRCNN, n: 5, up: d, residual: true, width: 32, local_mean: 7}
factor: 4
init: data/weights/net-x4.pt
train: [$HOME/.cache/thesislib/renders/v1/val/00005.npz, $HOME/.cache/thesislib/renders/v1/val/00006.npz,
  $HOME/.cache/thesislib/renders/v1/val/00007.npz, $HOME/.cache/thesislib/renders/v1/val/00008.npz,
  $HOME/.cache/thesislib/renders/v1/val/00009.npz, $HOME/.cache/thesislib/renders/v1/val/00010.npz,
  $HOME/.cache/thesislib/renders/v1/val/00011.npz, $HOME/.cache/thesislib/renders/v1/val/00012.npz,
  $HOME/.cache/thesislib/renders/v1/val/00013.npz, $HOME/.cache/thesislib/renders/v1/val/00014.npz,
  $HOME/.cache/thesislib/renders/v1/val/00015.npz, $HOME/.cache/thesislib/renders/v1/val/00016.npz,
  $HOME/.cache/thesislib/renders/v1/val/00017.npz, $HOME/.cache/thesislib/renders/v1/val/00018.npz,
  $HOME/.cache/thesislib/renders/v1/val/00019.npz, $HOME/.cache/thesislib/renders/v1/val/00020.npz,
  $HOME/.cache/thesislib/renders/v1/val/00021.npz, $HOME/.cache/thesislib/renders/v1/val/00022.npz,
  $HOME/.cache/thesislib/renders/v1/val/00023.npz, $HOME/.cache/thesislib/renders/v1/val/00024.npz,
  $HOME/.cache/thesislib/renders/v1/train/00000.npz, $HOME/.cache/thesislib/renders/v1/train/00001.npz,
  $HOME/.cache/thesislib/renders/v1/train/00002.npz, $HOME/.cache/thesislib/renders/v1/train/00003.npz,
  $HOME/.cache/thesislib/renders/v1/train/00004.npz, $HOME/.cache/thesislib/renders/v1/train/00005.npz,
  $HOME/.cache/thesislib/renders/v1/train/00006.npz, $HOME/.cache/thesislib/renders/v1/train/00007.npz,
  $HOME/.cache/thesislib/renders/v1/train/00008.npz, $HOME/.cache/thesislib/renders/v1/train/00009.npz,
  $HOME/.cache/thesislib/renders/v1/train/00010.npz, $HOME/.cache/thesislib/renders/v1/train/00011.npz,
  $HOME/.cache/thesislib/renders/v1/train/00012.npz, $HOME/.cache/thesislib/renders/v1/train/00013.npz,
  $HOME/.cache/thesislib/renders/v1/train/00014.npz, $HOME/.cache/thesislib/renders/v1/train/00015.npz,
  $HOME/.cache/thesislib/renders/v1/train/00016.npz, $HOME/.cache/thesislib/renders/v1/train/00017.npz,
  $HOME/.cache/thesislib/renders/v1/train/00018.npz, $HOME/.cache/thesislib/renders/v1/train/00019.npz,
  $HOME/.cache/thesislib/renders/v1/train/00020.npz, $HOME/.cache/thesislib/renders/v1/train/00021.npz,
  $HOME/.cache/thesislib/renders/v1/train/00022.npz, $HOME/.cache/thesislib/renders/v1/train/00023.npz,
  $HOME/.cache/thesislib/renders/v1/train/00024.npz, $HOME/.cache/thesislib/renders/v1/train/00025.npz,
  $HOME/.cache/thesislib/renders/v1/train/00026.npz, $HOME/.cache/thesislib/renders/v1/train/00027.npz,
  $HOME/.cache/thesislib/renders/v1/train/00028.npz, $HOME/.cache/thesislib/renders/v1/train/00029.npz,
  $HOME/.cache/thesislib/renders/v1/train/00030.npz, $HOME/.cache/thesislib/renders/v1/train/00031.npz,
  $HOME/.cache/thesislib/renders/v1/train/00032.npz, $HOME/.cache/thesislib/renders/v1/train/00033.npz,
  $HOME/.cache/thesislib/renders/v1/train/00034.npz, $HOME/.cache/thesislib/renders/v1/train/00035.npz,
  $HOME/.cache/thesislib/renders/v1/train/00036.npz, $HOME/.cache/thesislib/renders/v1/train/00037.npz,
  $HOME/.cache/thesislib/renders/v1/train/00038.npz, $HOME/.cache/thesislib/renders/v1/train/00039.npz,
  $HOME/.cache/thesislib/renders/v1/train/00040.npz, $HOME/.cache/thesislib/renders/v1/train/00041.npz,
  $HOME/.cache/thesislib/renders/v1/train/00042.npz, $HOME/.cache/thesislib/renders/v1/train/00043.npz,
  $HOME/.cache/thesislib/renders/v1/train/00044.npz, $HOME/.cache/thesislib/renders/v1/train/00045.npz,
  $HOME/.cache/thesislib/renders/v1/train/00046.npz, $HOME/.cache/thesislib/renders/v1/train/00047.npz,
  $HOME/.cache/thesislib/renders/v1/train/00048.npz, $HOME/.cache/thesislib/renders/v1/train/00049.npz,
  $HOME/.cache/thesislib/renders/v1/train/00050.npz, $HOME/.cache/thesislib/renders/v1/train/00051.npz,
  $HOME/.cache/thesislib/renders/v1/train/00052.npz, $HOME/.cache/thesislib/renders/v1/train/00053.npz,
  $HOME/.cache/thesislib/renders/v1/train/00054.npz, $HOME/.cache/thesislib/renders/v1/train/00055.npz,
  $HOME/.cache/thesislib/renders/v1/train/00056.npz, $HOME/.cache/thesislib/renders/v1/train/00057.npz,
  $HOME/.cache/thesislib/renders/v1/train/00058.npz, $HOME/.cache/thesislib/renders/v1/train/00059.npz]
val: [$HOME/.cache/thesislib/renders/v1/val/00000.npz, $HOME/.cache/thesislib/renders/v1/val/00001.npz,
  $HOME/.cache/thesislib/renders/v1/val/00002.npz, $HOME/.cache/thesislib/renders/v1/val/00003.npz,
  $HOME/.cache/thesislib/renders/v1/val/00004.npz]
loss: {name: huber, eps: 0.0408}
lr: 0.0003
batch_size: 16
epochs: 25
patches_per_map: 16
patch_size: 128
seed: 0
degradations:
- {method: bicubic, noise: benchmark, weight: 0.8}
- {method: bicubic, noise: null, weight: 0.1}
- {method: nearest, noise: null, weight: 0.1}
val_degradation: {method: bicubic, noise: benchmark}
quantize: true
val_size: 384
val_metric: MAE
threads: 1
scaling:
  offset: 145.0
  scale: 25.0
  train_range: [70.0, 220.0]
out_dir: $HOME/.cache/thesislib/train/net-x4-ft
