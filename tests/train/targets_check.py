"""training.md §7.3-1 target checks with hand-computed values (no network): CenterPoint targets of
one car on the 0.4 m grid, out-of-range and x in (-cell, 0) cases, two objects in one cell, the
Gaussian focal loss of a known cell, DINO's denoising groups / mask / slot indices, and the
virtual-camera prompt warp against the image warp."""
import math

import numpy as np
import torch

from p3d_ref import bev_model as bm
from p3d_ref import train_dino as tdn
from p3d_ref import train_targets as tt

cfg = dict(bm.R101_256)  # 256x256 target grid, cell 0.4 m
car = [20.3, -5.1, -1.0, 1.8, 4.5, 1.5, 0.3, 0.0, 0.0]
(hm, anno, ind, mask) = tt.sample_targets(np.array([car]), np.array([0]), cfg)[0]
assert hm.shape == (1, 256, 256) and mask[0] == 1 and mask[1:].sum() == 0
assert ind[0] == 115 * 256 + 50, ind[0]
assert abs(anno[0, 0] - 0.75) < 1e-4 and abs(anno[0, 1] - 0.25) < 1e-4, anno[0, :2]
assert abs(anno[0, 2] + 1.0) < 1e-6
assert np.allclose(anno[0, 3:6], np.log([1.8, 4.5, 1.5]), atol=1e-6)
assert np.allclose(anno[0, 6:8], [math.sin(0.3), math.cos(0.3)], atol=1e-6)
assert hm[0, 115, 50] == 1.0
assert abs(hm[0, 115, 51] - math.exp(-1 / (2 * (5 / 6) ** 2))) < 1e-6  # 0.4868, radius 2
assert (hm[0] > 0).sum() == 25 and hm[0, 115, 53] == 0 and hm[0, 118, 50] == 0  # 5x5 support
assert max(2, int(tt.gaussian_radius(4.5 / 0.4, 1.8 / 0.4))) == 2
# out of range (x beyond 102.4) and x in (-0.4, 0): kept with a negative offset (truncation)
(hm2, anno2, ind2, mask2) = tt.sample_targets(np.array([[110.0] + car[1:], [-0.2] + car[1:]]), np.array([0, 0]), cfg)[0]
assert mask2[0] == 0 and mask2[1] == 1 and ind2[1] == 115 * 256 + 0 and abs(anno2[1, 0] + 0.5) < 1e-4
# two objects in one cell: two rows with the same ind; one peak
(hm3, _, ind3, mask3) = tt.sample_targets(np.array([car, [20.35] + car[1:]]), np.array([0, 0]), cfg)[0]
assert mask3[:2].tolist() == [1, 1] and ind3[0] == ind3[1] and (hm3 == 1).sum() == 1
# another task's label lands in its own task, not in task 0
t = tt.sample_targets(np.array([car]), np.array([8]), cfg)  # pedestrian: task 5, local class 0
assert t[0][3].sum() == 0 and t[5][3][0] == 1 and t[5][0][0, 115, 50] == 1.0
# Gaussian focal loss of a positive cell at logit 0: -log(0.5) * 0.5^2; negative at y = 0: -log(0.5) * 0.5^2
l = tt.gaussian_focal_loss(torch.zeros(1, 1, 1, 2), torch.tensor([[[[1.0, 0.0]]]]))
assert abs(float(l) - 2 * math.log(2) * 0.25) < 1e-5, float(l)

# DINO denoising: M = 7 GT in the larger image -> G = 200 // 14 = 14 groups, pad = 196
m = tdn.build(tdn.make_config({}))
gen = torch.Generator().manual_seed(0)
boxes = torch.rand(7, 4) * 0.3 + 0.2
targets = [{"labels": torch.randint(0, 3, (7,), generator=gen), "boxes": boxes},
           {"labels": torch.zeros(3, dtype=torch.long), "boxes": boxes[:3]}]
content, boxlog, mask, meta = tdn.prepare_dn(targets, m, gen)
assert meta == dict(pad=196, G=14, M=7), meta
Q = m.cfg["num_queries"]
assert mask.shape == (196 + Q, 196 + Q)
assert mask[196:, :196].all() and not mask[196:, 196:].any()      # matching queries see no DN query
assert not mask[:196, 196:].any()                                 # DN queries see the matching ones
assert not mask[14:28, 14:28].any() and mask[14:28, :14].all() and mask[14:28, 28:196].all()
idx = tdn.dn_indices(targets, meta)
assert idx[0][0][:8].tolist() == [0, 1, 2, 3, 4, 5, 6, 14] and idx[1][0][:4].tolist() == [0, 1, 2, 14]
# image 1 has 3 GT: its slots 3..6 of every copy are padding (content 0)
assert content[1, 3:7].abs().sum() == 0 and content[1, 0].abs().sum() > 0
# virtual-camera augmentation: the prompt warp follows the image warp (a white rectangle's hull)
from p3d_ref import train_data as td
img = np.zeros((180, 320, 3), np.uint8)
img[60:100, 150:230] = 255
K = np.array([[300.0, 0, 161.3], [0, 300.0, 88.7], [0, 0, 1]])
for params in ((1.15, 6.0, 1.5), (0.85, -5.0, -2.0)):
    out, K2, T2, warp = td.recam(img, K, np.eye(4), params)
    ys, xs = np.nonzero(out[..., 0] > 127)
    got = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
    pred = td.warp_boxes([[150, 60, 230, 100]], warp, (320, 180))[0]
    assert max(abs(a - b) for a, b in zip(got, pred)) < 1.5, (params, got, pred)
    assert abs(K2[0, 0] - 300 * params[0]) < 1e-9 and K2[0, 2] == K[0, 2]
print("targets_check: ok")
