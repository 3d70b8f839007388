# net-x4-nf: net-x4 fine-tuned for the noise-free benchmark (Table 3.6, nearest-neighbour inputs).
# The thesis generates the training inputs "in the same way the input for the benchmarks is
# generated" (§3.4.1), so its Table 3.6 Net saw noise-free nearest down-sampling, while its
# Table 3.7 Net saw bicubic + noise. net-x4 (mostly noisy inputs, Huber eps = 1.02 px) does not
# beat bicubic on every noise-free scene: its Huber loss is quadratic, i.e. nearly flat, for the
# sub-pixel errors that decide this benchmark, and rounding the training inputs to integers
# hides that nearest samples are exact. So this run starts from data/weights/net-x4.pt (init)
# and trains on nearest inputs only, without noise and without rounding, with the MAE loss
# (Eq. 3.41; Table 3.2: MAE ~ the best Huber), Adam lr 5e-4, model selection on nearest
# noise-free validation inputs. Same maps, patches and network as net-x4.yaml.
# epochs: 8 (12 for net-x2-nf; cut to fit the session: the CPU was shared with other jobs).
model:
  name: MSRCNN
  n: 5
  up: d
  residual: true
  width: 32
  local_mean: 7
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
loss:
  name: mae
lr: 0.0005
batch_size: 16
epochs: 8
patches_per_map: 16
patch_size: 128
seed: 0
degradations:
- method: nearest
  noise: null
  weight: 1.0
val_degradation:
  method: nearest
  noise: null
quantize: false
val_size: 384
val_metric: MAE
threads: 1
scaling:
  offset: 145.0
  scale: 25.0
  train_range:
  - 70.0
  - 220.0
out_dir: $HOME/.cache/thesislib/train/net-x4-nf
init: data/weights/net-x4.pt
