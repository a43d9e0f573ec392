#!/usr/bin/env python3
"""Compare universal6d's RANSAC + Umeyama with what users would pick instead.

Runs, on the same generated correspondences (M = 50, 100, 500; 50 % outliers;
1,000 hypotheses; threshold 1 % of the target extent):
  * universal6d-registration (Rust, through `cargo bench --bench peers`),
  * scikit-image `measure.ransac` with `SimilarityTransform` (Zero-Pose's choice),
  * Open3D `registration_ransac_based_on_correspondence` with scaling.
Prints median time per run and accuracy side by side, with speed ratios.

Usage: python3 compare.py [SEEDS]      (installs the peers into .venv-peers)
"""
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[4]
VENV = ROOT / ".venv-peers"
OUT = ROOT / "target" / "peers"


def ensure_venv():
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.check_call([sys.executable, "-m", "venv", str(VENV)])
        subprocess.check_call([str(py), "-m", "pip", "install", "-q", "numpy", "scikit-image", "open3d-cpu"])
    if Path(sys.prefix).resolve() != VENV.resolve():
        os.execv(str(py), [str(py), __file__] + sys.argv[1:])


def load(path):
    lines = path.read_text().splitlines()
    head = [float(v) for v in lines[0].split()]
    import numpy as np
    T = np.array(head[:16]).reshape(4, 4)
    extent, thr = head[16], head[17]
    data = np.array([[float(v) for v in l.split()] for l in lines[1:]])
    return T, extent, thr, data[:, :3], data[:, 3:]


def errors(T_est, T, extent):
    import numpy as np
    def split(M):
        sR = M[:3, :3]
        s = np.cbrt(np.linalg.det(sR))
        return sR / s, M[:3, 3], s
    R1, t1, s1 = split(T_est)
    R0, t0, s0 = split(T)
    c = np.clip((np.trace(R1.T @ R0) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c)), np.linalg.norm(t1 - t0) / extent, abs(s1 / s0 - 1)


def run_skimage(src, dst, thr, seed):
    from skimage.measure import ransac
    from skimage.transform import SimilarityTransform
    import numpy as np
    t0 = time.perf_counter()
    model, inl = ransac((src, dst), SimilarityTransform, min_samples=3, residual_threshold=thr,
                        max_trials=1000, stop_probability=1.0, rng=seed)
    dt = time.perf_counter() - t0
    return dt, (model.params if model is not None else None), int(inl.sum()) if inl is not None else 0


def run_open3d(src, dst, thr, seed):
    import open3d as o3d
    import numpy as np
    o3d.utility.random.seed(seed)
    a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    corr = o3d.utility.Vector2iVector(np.stack([np.arange(len(src))] * 2, 1).astype(np.int32))
    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    res = reg.registration_ransac_based_on_correspondence(
        a, b, corr, thr, reg.TransformationEstimationPointToPoint(with_scaling=True), 3, [],
        reg.RANSACConvergenceCriteria(1000, 1.0))
    dt = time.perf_counter() - t0
    return dt, np.asarray(res.transformation), len(res.correspondence_set)


def main():
    ensure_venv()
    import numpy as np
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    subprocess.check_call(["cargo", "bench", "-q", "-p", "universal6d-registration", "--bench", "peers", "--",
                           str(OUT), str(seeds)], cwd=ROOT)
    ours = {}
    for line in (OUT / "universal6d.tsv").read_text().splitlines()[1:]:
        m, seed, ms, rot, tr, sc, inl = line.split("\t")
        ours[(int(m), int(seed))] = (float(ms), float(rot), float(tr), float(sc))
    import open3d as o3d
    import skimage
    print(f"peers: scikit-image {skimage.__version__}, open3d {o3d.__version__}; threads: "
          f"{os.cpu_count()} cores; {seeds} seeds per M; times are medians, accuracy means / success rate "
          f"(rot < 1 deg and trans < 1 % of extent)")
    rows = []
    for m in (50, 100, 500):
        acc = {"universal6d": [], "scikit-image": [], "open3d": []}
        for seed in range(seeds):
            T, extent, thr, src, dst = load(OUT / f"m{m}_s{seed}.txt")
            ms, rot, tr, sc = ours[(m, seed)]
            acc["universal6d"].append((ms, rot, tr, sc))
            for name, fn in (("scikit-image", run_skimage), ("open3d", run_open3d)):
                times = []
                for _ in range(3):
                    dt, M, _ = fn(src, dst, thr, seed)
                    times.append(dt * 1e3)
                e = errors(M, T, extent) if M is not None else (np.nan, np.nan, np.nan)
                acc[name].append((float(np.median(times)),) + tuple(e))
        base = np.median([a[0] for a in acc["universal6d"]])
        for name, vals in acc.items():
            v = np.array(vals)
            ok = np.mean((v[:, 1] < 1.0) & (v[:, 2] < 0.01)) * 100
            t = np.median(v[:, 0])
            rows.append((m, name, t, t / base, np.nanmean(v[:, 1]), np.nanmean(v[:, 2]) * 100, np.nanmean(v[:, 3]) * 100, ok))
    print(f"| M | implementation | ms / run | time vs universal6d | rot err (deg) | trans err (% extent) | scale err (%) | success (%) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.1f}x | {r[4]:.4f} | {r[5]:.4f} | {r[6]:.4f} | {r[7]:.0f} |")


if __name__ == "__main__":
    main()
