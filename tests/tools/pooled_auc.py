"""Recomputes a sweep's pooled AUCs from its job results and the YCB-Video ground truth,
independently of the project: per (mode, object, tracker, seed), ADD and ADD-S of every
frame of every job of that object (from the job's per-frame estimate and the scene's
-meta.mat), pooled, then the YCB-Video toolbox's VOCap up to 10 cm.

Usage: python pooled_auc.py SWEEP_DIR MODELS_DIR
Prints [{"mode", "object", "tracker", "seed", "frames", "auc_add", "auc_add_s"}, ...].
Used by tests/sweep.rs.
"""

import glob
import json
import os
import sys

import numpy as np
import scipy.io as sio
from scipy.spatial import cKDTree

sweep, models = sys.argv[1], sys.argv[2]
classes = sorted(d for d in os.listdir(models) if d[0].isdigit())


def vocap(d, max_d=0.1):
    """Right-end sum of the accuracy over the sorted thresholds, as the toolbox does."""
    d = np.sort(np.where(d > max_d, np.inf, d))
    n = len(d)
    acc = np.arange(1, n + 1) / n
    keep = np.isfinite(d)
    if not keep.any():
        return 0.0
    rec = np.r_[0, d[keep], max_d]
    prec = np.r_[0, acc[keep], acc[keep][-1]]
    prec = np.maximum.accumulate(prec)
    idx = np.where(rec[1:] != rec[:-1])[0] + 1
    return float(np.sum((rec[idx] - rec[idx - 1]) * prec[idx]) / max_d)


pooled = {}
for path in sorted(glob.glob(os.path.join(sweep, "jobs", "*.json"))):
    job = json.load(open(path))
    if job.get("error") or not job.get("object"):
        continue
    m = job["object"]
    obj = m["object"]
    pts = np.loadtxt(os.path.join(models, obj, "points.xyz"))
    metas = sorted(glob.glob(os.path.join(m["sequence"], "*-meta.mat")))
    cls = classes.index(obj) + 1
    key = (m["mode"], obj, m["tracker"], m["seed"])
    adds, adds_s = pooled.setdefault(key, ([], []))
    for f in m["frames"]:
        meta = sio.loadmat(metas[f["frame"]])
        k = list(meta["cls_indexes"].ravel()).index(cls)
        gt = meta["poses"][:, :, k]
        T = np.array(f["camera_from_object"], float).reshape(4, 4)
        p_gt = pts @ gt[:, :3].T + gt[:, 3]
        p_est = pts @ T[:3, :3].T + T[:3, 3]
        adds.append(np.linalg.norm(p_gt - p_est, axis=1).mean())
        adds_s.append(cKDTree(p_est).query(p_gt)[0].mean())

out = []
for (mode, obj, tracker, seed), (adds, adds_s) in sorted(pooled.items()):
    out.append({"mode": mode, "object": obj, "tracker": tracker, "seed": seed,
                "frames": len(adds), "auc_add": vocap(np.array(adds)),
                "auc_add_s": vocap(np.array(adds_s))})
print(json.dumps(out))
