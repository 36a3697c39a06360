#!/usr/bin/python3
"""Measures how OpenCV resizes (the engine's choice) differ from PIL's default bicubic resize
(BEVHeight's training/eval path) for the DAIR test-time resize 1920x1080 -> 1536x864, on a
synthetic image with smooth regions, hard edges, thin lines and sensor noise. Prints uint8
differences and the difference in normalised network input units. docs/bevheight-io.md quotes it."""
import sys

import cv2
import numpy as np
from PIL import Image
import PIL

rng = np.random.default_rng(0)
H, W = 1080, 1920
yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
img = 110 + 60 * np.sin(xx / 97.0) * np.cos(yy / 53.0)                     # smooth shading
img = np.stack([img, img * 0.9 + 10, img * 0.8 + 20], -1)
for _ in range(60):                                                         # hard-edged boxes ("cars")
    x0, y0 = rng.integers(0, W - 200), rng.integers(H // 3, H - 100)
    img[y0:y0 + rng.integers(30, 100), x0:x0 + rng.integers(40, 200)] = rng.integers(0, 256, 3)
for _ in range(40):                                                         # thin lines ("lane marks")
    y = rng.integers(0, H - 2)
    img[y:y + 2, :] = 235
img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)  # RGB

pil = np.asarray(Image.fromarray(img).resize((1536, 864))).astype(np.float64)  # default filter
std = np.array([58.395, 57.12, 57.375])
print(f"Pillow {PIL.__version__}, OpenCV {cv2.__version__}; 1920x1080 -> 1536x864, synthetic image")
for name, flag in [("cubic", cv2.INTER_CUBIC), ("linear", cv2.INTER_LINEAR), ("area", cv2.INTER_AREA)]:
    cv = cv2.resize(img, (1536, 864), interpolation=flag).astype(np.float64)
    d = np.abs(cv - pil)
    print(f"cv2 {name:6s} vs PIL bicubic: mean |d| {d.mean():.3f}  p99 {np.percentile(d, 99):.1f}  max {d.max():.0f}"
          f"  identical {100 * (d == 0).mean():.1f}%  mean |d|/std {(d / std).mean():.4f}")
sys.exit(0)
