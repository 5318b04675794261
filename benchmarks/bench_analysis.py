"""Speed and accuracy of the video analysis (``analysis/``), both methods, run by hand.

    .venv/bin/python benchmarks/bench_analysis.py [--quick] [--no-sweep]
    .venv/bin/python benchmarks/bench_analysis.py --labels

Speed (default):

1. Builds a 1080p test video in a temporary folder: the TaL lip close-up (shared data, 302x230,
   60 fps, mouth ~195 px) enlarged 4.1x (bicubic) so that the mouth is 800 px wide, mp4v.
2. Both methods side by side (``lips``, the default, and ``threshold``), in one run: the analysis
   alone (box crops decoded once and held in memory, one OpenCV thread, default work width) of
   the 800 px mouth, and end to end on the 15 GRID clips with a given box; frames/s of each and
   their ratio.
3. Work-width sweep (default method): the analysis alone at several work widths, each run's
   metrics compared with the full-resolution run: per frame (median and 95th percentile of the
   relative error, frames whose largest opening is at least 0.005 W^2) and per curve (mean
   absolute difference over the curve's maximum). The same on a synthetic 800 px mouth drawn with
   anti-aliased edges (an opening that grows, with a central bridge that breaks). Then the naive
   threshold pipeline (full resolution, kernel 11) on a 1000x500 crop, for reference.
4. End to end on the 1080p file: decoding alone vs ``extract`` with a given box.
5. End to end on the GRID clips: decoding alone vs ``extract`` with a given box (found once,
   untimed, by ``--box auto``), and with ``--box auto`` timed too.

Accuracy (``--labels``): per clip, both methods against the references of issue 11 --

* ``tal80dlc`` hand labels: the height of the largest opening against the labelled largest
  aperture, both over the labelled mouth width (median and 90th percentile of |error|, median
  signed error, open/closed agreement with the label's ``open``), with the box from the labelled
  corners and with ``--box auto`` (and the auto box's width against the labelled corner
  distance on rest frames), then, for the lips method with the auto box, every frame off by more
  than 0.05 W or whose open/closed disagrees with the label (clip, frame, label, error, count);
* GRID: Pearson r of the total opening area with FaceMesh's inner-lip area, auto box and box
  from the FaceMesh corners;
* the TaL close-up with the defaults: width at frame 156, frames 16 and 96, rest frames.

Prints a table per part and a final one-line summary. End-to-end timings alternate runs and keep
the best of each, since other jobs may share the machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from analysis import auto_box, extract  # noqa: E402
from analysis.roi import box_from_corners  # noqa: E402
from analysis.video import iter_frames  # noqa: E402
from jaxlips.shared_data import shared_path  # noqa: E402

TAL = shared_path("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4")
GRID = sorted(shared_path("data", "real", "grid").glob("*.mpg"))
TAL80 = shared_path("data", "real", "tal80dlc")
FACEMESH = shared_path("data", "real", "grid", "facemesh")
METHODS = ("lips", "threshold")
TAL_BOX = (60, 45, 195, 175)  # hand-placed on frame 0 (corners at x = 60 and 255)
SCALE = 800 / 195  # mouth exactly 800 px wide


def make_1080p(path: Path, n_max: int) -> tuple[int, int, int, int]:
    """Write the enlarged TaL clip; returns the box (x, y, w, h) of the mouth in it."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 60, (1920, 1080))
    if not w.isOpened():
        raise SystemExit("cannot write an mp4v video here")
    ox = oy = None
    for f in iter_frames(TAL):
        if f.index >= n_max:
            break
        big = cv2.resize(f.image, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_CUBIC)
        h, ww = big.shape[:2]
        ox, oy = (1920 - ww) // 2, max(0, (1080 - h) // 2)
        canvas = np.full((1080, 1920, 3), 110, np.uint8)
        canvas[oy : oy + min(h, 1080), ox : ox + ww] = big[:1080]
        w.write(canvas)
    w.release()
    x, y, bw, bh = TAL_BOX
    return (ox + round(x * SCALE), oy + round(y * SCALE), round(bw * SCALE), round(bh * SCALE))


def decode_only(path: Path) -> tuple[int, float]:
    """Frames and seconds to decode ``path`` with timestamps, as ``iter_frames`` does."""
    t0 = time.perf_counter()
    n = 0
    for _ in iter_frames(path):
        n += 1
    return n, time.perf_counter() - t0


def best_pair(k: int, fa, fb):
    """Best (smallest) times of ``fa`` and ``fb`` over ``k`` alternating runs: robust to the
    load drifting while the benchmark runs (other jobs share this machine's two cores)."""
    ta = tb = float("inf")
    out = None
    for _ in range(k):
        t0 = time.perf_counter()
        out = fa()
        ta = min(ta, time.perf_counter() - t0)
        t0 = time.perf_counter()
        fb()
        tb = min(tb, time.perf_counter() - t0)
    return ta, tb, out


def best_of(k: int, fn):
    best = None
    out = None
    for _ in range(k):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best = dt if best is None or dt < best else best
    return best, out


def rel_errors(ref, cur):
    """Per metric: (median, p95) of the per-frame relative error where the reference's largest
    opening has area >= 0.005 W^2, and mean |difference| / max of the reference curve."""
    out = {}
    mask = ref.area >= 0.005
    for name in ("area", "width", "height"):
        a, b = getattr(ref, name), getattr(cur, name)
        e = np.abs(b[mask] - a[mask]) / a[mask]
        out[name] = (float(np.median(e)), float(np.percentile(e, 95)), float(np.abs(b - a).mean() / a.max()))
    return out


def synthetic_mouth(n: int, w: int = 800) -> list[np.ndarray]:
    """An 800 px mouth (box w x 0.9 w): skin, lips, closed for the first 10 % of ``n`` frames,
    then a dark opening that grows, split by a lip-coloured central bridge at first; anti-aliased."""
    h = int(0.9 * w)
    cy = int(0.35 * w)
    frames = []
    for i in range(n):
        f = np.empty((h, w, 3), np.uint8)
        f[:] = (120, 150, 205)
        shade = np.linspace(0.9, 1.05, h)[:, None, None]
        f = np.clip(f * shade, 0, 255).astype(np.uint8)
        cv2.ellipse(f, (w // 2, cy), (w // 2 - 2, int(0.12 * w)), 0, 0, 360, (80, 70, 170), -1, cv2.LINE_AA)
        s = (i + 1) / n - 0.1  # closed at rest for the first 10 % of the frames
        if s <= 0:
            frames.append(f)
            continue
        a, b = int(0.42 * w * min(1, 0.3 + s)), max(2, int(0.16 * w * s))
        cv2.ellipse(f, (w // 2, cy), (a, b), 0, 0, 360, (25, 20, 35), -1, cv2.LINE_AA)
        if s < 0.4:
            cv2.rectangle(f, (w // 2 - int(0.02 * w), 0), (w // 2 + int(0.02 * w), h), (80, 70, 170), -1, cv2.LINE_AA)
        frames.append(f)
    return frames


def sweep(label: str, crops: list[np.ndarray], reps: int) -> dict:
    n = len(crops)
    h, w = crops[0].shape[:2]
    _, full = best_of(1, lambda: extract(crops, box=(0, 0, w, h), work_width=None, check_mouth=False))
    print(f"\nwork-width sweep ({full.info['method']}, calibrated per run), {label}: "
          f"{int((full.area >= 0.005).sum())}/{n} frames with an opening >= 0.005 W^2")
    print("work px  kernel  analysis fps |  per frame median/p95 rel. error, and curve mean|d|/max")
    print("                              |  area                    width                   height")
    rows = {}
    for ww in (100, 133, 160, 200, 266, 400, None):
        dt, cur = best_of(reps, lambda: extract(crops, box=(0, 0, w, h), work_width=ww, check_mouth=False))
        e = rel_errors(full, cur)
        rows[ww] = (n / dt, e, cur.info["work_width"])
        fmt = lambda t: f"{100 * t[0]:5.2f}/{100 * t[1]:5.2f}, {100 * t[2]:5.2f}%"  # noqa: E731
        print(f"{cur.info['work_width']:>7}  {cur.info['kernel']:>6}  {n / dt:12.0f} |  {fmt(e['area'])}"
              f"    {fmt(e['width'])}    {fmt(e['height'])}")
    return rows


def side_by_side(crops: list[np.ndarray], reps: int) -> dict:
    """Analysis alone of the 800 px mouth (default work width), both methods alternating."""
    h, w = crops[0].shape[:2]
    run = {m: (lambda m=m: extract(crops, box=(0, 0, w, h), method=m, check_mouth=False)) for m in METHODS}
    t_l, t_t, _ = best_pair(reps, run["lips"], run["threshold"])
    return {"lips": len(crops) / t_l, "threshold": len(crops) / t_t}


def grid_side_by_side(reps: int) -> dict:
    """End to end on the GRID clips with a given box (found once, untimed), both methods."""
    boxes = {p: auto_box(p).box for p in GRID}
    frames, tot = 0, {m: 0.0 for m in METHODS}
    for p in GRID:
        t_l, t_t, c = best_pair(reps, lambda: extract(p, box=boxes[p], method="lips"),
                                lambda: extract(p, box=boxes[p], method="threshold"))
        frames += len(c)
        tot["lips"] += t_l
        tot["threshold"] += t_t
    return {m: frames / tot[m] for m in METHODS} | {"frames": frames}


def _rows(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def labels() -> int:
    """Per-clip accuracy of both methods against tal80dlc labels, GRID FaceMesh and the TaL clip."""
    names = sorted(p.stem for p in (TAL80 / "labels").glob("*.csv"))
    print(f"tal80dlc: {len(names)} labelled clips; |e| = |height - labelled largest aperture| / labelled width")
    allerr = {(m, k): [] for m in METHODS for k in ("label", "auto")}
    allagree = {key: [] for key in allerr}
    boxw = []
    worst = []  # lips, auto box: (clip, frame, label / W, error, agrees, count)
    hdr = "clip       frames | " + " | ".join(f"{m:>9} {k:<5} med|e|  p90|e|  bias  agree" for m in METHODS for k in ("label", "auto"))
    print(hdr + " | auto box w/W-1")
    for name in names:
        rows = _rows(TAL80 / "labels" / f"{name}.csv")
        frames = list(iter_frames(TAL80 / "videos" / f"{name}.avi"))
        med = lambda k: float(np.median([float(r[k]) for r in rows]))  # noqa: E731
        y = float(np.median([0.5 * (float(r["leftLip_y"]) + float(r["rightLip_y"])) for r in rows]))
        h, w = frames[0].image.shape[:2]
        label_box = box_from_corners(med("leftLip_x"), med("rightLip_x"), y, w, h)
        cells = []
        for m in METHODS:
            for kind, box in (("label", label_box), ("auto", "auto")):
                c = extract(frames, box=box, method=m)
                e, a = [], []
                for r in rows:
                    i, W = int(r["frame"]), float(r["mouth_width_px"])
                    lab = max(float(r[k]) for k in ("aperture_left_px", "aperture_mid_px", "aperture_right_px"))
                    e.append(c.height[i] * c.mouth_width_px / W - lab / W)
                    a.append(bool(int(r["open"])) == bool(c.count[i] > 0))
                    if m == "lips" and kind == "auto" and (abs(e[-1]) > 0.05 or not a[-1]):
                        worst.append((name, i, lab / W, e[-1], a[-1], int(c.count[i])))
                e = np.array(e)
                allerr[m, kind] += e.tolist()
                allagree[m, kind] += a
                cells.append(f"{np.median(np.abs(e)):16.3f}  {np.percentile(np.abs(e), 90):6.3f} "
                             f"{np.median(e):+5.2f}  {np.mean(a):5.2f}")
                if m == "lips" and kind == "auto":
                    rest = [float(r["mouth_width_px"]) for r in rows if r["open"] == "0"] or [
                        float(r["mouth_width_px"]) for r in rows]
                    boxw.append(c.box.w / np.median(rest) - 1)
        print(f"{name:<10} {len(rows):>6} | " + " | ".join(cells) + f" | {boxw[-1]:+.2f}")
    cells = []
    for key in allerr:
        e = np.array(allerr[key])
        cells.append(f"{np.median(np.abs(e)):16.3f}  {np.percentile(np.abs(e), 90):6.3f} "
                     f"{np.median(e):+5.2f}  {np.mean(allagree[key]):5.2f}")
    bw = np.abs(boxw)
    print(f"{'ALL':<10} {len(allerr['lips', 'label']):>6} | " + " | ".join(cells)
          + f" | within 5 %: {(bw <= 0.05).sum()}/{len(bw)}, median {np.median(bw):.2f}")
    print("(issue 11 targets: median |e| <= 0.02, p90 <= 0.05, agreement >= 0.95, auto box within 5 %)")
    off = [x for x in worst if abs(x[3]) > 0.05]
    print(f"lips, auto box: {len(off)} frames off by more than 0.05 W ({sum(x[3] < 0 for x in off)} too low), "
          f"{sum(not x[4] for x in worst)} open/closed disagreements; clip frame label/W error [count, x = disagrees]:")
    print("  " + "; ".join(f"{n} f{i} {lab:.3f} {err:+.3f} [{k}{'' if ok else ' x'}]" for n, i, lab, err, ok, k in worst))

    print("\nGRID: Pearson r of the total opening area with FaceMesh's inner-lip area (target >= 0.9)")
    print("clip      " + "  ".join(f"{m:>9}/{k:<8}" for m in METHODS for k in ("auto", "facemesh")))
    rs = {}
    for path in sorted(FACEMESH.glob("*.csv")):
        rows = _rows(path)
        ok = np.array([r["face"] == "1" and r["inner_area_px2"] != "" for r in rows])
        ref = np.array([float(r["inner_area_px2"]) if o else np.nan for r, o in zip(rows, ok)])
        med = lambda k: float(np.median([float(r[k]) for r, o in zip(rows, ok) if o]))  # noqa: E731
        frames = list(iter_frames(GRID[0].parent / f"{path.stem}.mpg"))
        h, w = frames[0].image.shape[:2]
        fm_box = box_from_corners(med("left_corner_x"), med("right_corner_x"),
                                  0.5 * (med("left_corner_y") + med("right_corner_y")), w, h)
        out = []
        for m in METHODS:
            for box in ("auto", fm_box):
                c = extract(frames, box=box, method=m)
                a = c.total_area * c.mouth_width_px**2
                n = min(len(a), len(ref))
                out.append(float(np.corrcoef(a[:n][ok[:n]], ref[:n][ok[:n]])[0, 1]))
        rs[path.stem] = out
        print(f"{path.stem:<9} " + "  ".join(f"{v:18.3f}" for v in out))
    others = np.array([v for k, v in rs.items() if k != "swiz3n"])
    print("min/median without swiz3n (moustache, known failure): "
          + "  ".join(f"{others[:, j].min():.2f}/{np.median(others[:, j]):.2f}" for j in range(others.shape[1])))

    print("\nTaL close-up, default options (targets: frame 156 >= 0.7 W, 16 and 96 open, rest closed)")
    rest = list(range(0, 10)) + list(range(126, 129)) + list(range(272, 298))
    for m in METHODS:
        c = extract(TAL, method=m)
        print(f"{m:>9}: width at 156 {c.width[156]:.2f} W; count at 16/96 {c.count[16]}/{c.count[96]}; "
              f"rest frames with an opening {int((c.count[rest] > 0).sum())}/{len(rest)}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer frames and repeats (smoke run)")
    ap.add_argument("--no-sweep", action="store_true", help="skip the work-width sweep (part 3)")
    ap.add_argument("--labels", action="store_true",
                    help="accuracy instead of speed: per-clip figures of both methods against the "
                    "tal80dlc hand labels, GRID FaceMesh and the TaL close-up")
    args = ap.parse_args()
    if args.labels:
        cv2.setNumThreads(1)
        return labels()
    if not TAL.exists():
        raise SystemExit(f"shared data missing: {TAL}")
    n_max = 120 if args.quick else 298
    reps = 1 if args.quick else 3
    cv2.setNumThreads(1)  # "on one core"
    load = os.getloadavg()
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} OpenCV thread(s); load average "
          f"{load[0]:.2f} on {os.cpu_count()} CPUs (timings are only meaningful on an idle machine)")

    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "tal_1080p.mp4"
        box = make_1080p(big, n_max)
        print(f"1080p test video: {n_max} frames, mouth box {box} (~{box[2]} px wide)")
        x, y, w, h = box
        crops = [f.image[y : y + h, x : x + w].copy() for f in iter_frames(big)]
        n = len(crops)

        # 2. both methods side by side
        sbs = side_by_side(crops, reps)
        print(f"\nanalysis alone, 800 px mouth, 1 thread: lips {sbs['lips']:.0f} fps, threshold "
              f"{sbs['threshold']:.0f} fps (lips/threshold {sbs['lips'] / sbs['threshold']:.2f})")

        # 3. work-width sweep (analysis only)
        if args.no_sweep:
            rows = syn_rows = None
            naive_fps = float("nan")
        else:
            rows = sweep("TaL close-up enlarged to an 800 px mouth", crops, reps)
            syn_rows = sweep("synthetic anti-aliased 800 px mouth", synthetic_mouth(n), reps)
            # 3. naive: full resolution, kernel 11, 1000x500 crop
            wide = [c[:500, : min(1000, c.shape[1])] for c in crops[: min(n, 60)]]
            pad = [np.pad(c, ((0, 500 - c.shape[0]), (0, 1000 - c.shape[1]), (0, 0)), mode="edge") for c in wide]
            dt, _ = best_of(1, lambda: extract(pad, box=(0, 0, 1000, 500), threshold=20, work_width=None,
                                               check_mouth=False))
            naive_fps = len(pad) / dt
            print(f"\nnaive pipeline (full resolution, kernel 11, 1000x500 crop): {naive_fps:.0f} fps")
            del pad, wide
        del crops

        # 4. end to end, 1080p
        dec_t, e2e_t, (n_dec, _) = best_pair(2 * reps, lambda: decode_only(big), lambda: extract(big, box=box))
        over_1080 = e2e_t / dec_t - 1
        print(f"\n1080p end to end ({n_dec} frames): decode only {n_dec / dec_t:.0f} fps, "
              f"extract {n_dec / e2e_t:.0f} fps, analysis adds {100 * over_1080:.1f} %")

    gsbs = grid_side_by_side(reps)
    print(f"\nGRID end to end with a given box ({gsbs['frames']} frames): lips {gsbs['lips']:.0f} fps, "
          f"threshold {gsbs['threshold']:.0f} fps (lips/threshold {gsbs['lips'] / gsbs['threshold']:.2f})")

    # 5. GRID end to end
    boxes = {p: auto_box(p).box for p in GRID}
    frames = 0
    dec_total = e2e_total = auto_total = 0.0
    for p in GRID:
        dt, et, (k, _) = best_pair(2 * reps, lambda: decode_only(p), lambda: extract(p, box=boxes[p]))
        at, _ = best_of(1, lambda: extract(p))
        frames += k
        dec_total += dt
        e2e_total += et
        auto_total += at
    grid_fps = frames / e2e_total
    over_grid = e2e_total / dec_total - 1
    print(f"\nGRID end to end ({len(GRID)} clips, {frames} frames): decode only {frames / dec_total:.0f} fps, "
          f"extract with a box {grid_fps:.0f} fps (+{100 * over_grid:.1f} % over decoding), "
          f"with --box auto {frames / auto_total:.0f} fps")

    med = lambda e: "/".join(f"{100 * e[k][0]:.2f}" for k in ("area", "width", "height"))  # noqa: E731
    sweep_text = "sweep skipped"
    if rows is not None:
        fps200, e200, _ = rows[200]
        sweep_text = (f"analysis of an 800 px mouth at 200 px: {fps200:.0f} fps on 1 thread (naive full-res "
                      f"{naive_fps:.0f} fps); median per-frame error vs full res area/width/height "
                      f"{med(e200)}% (TaL) {med(syn_rows[200][1])}% (synthetic)")
    print(
        f"\nSUMMARY both methods (lips/threshold): 800 px analysis {sbs['lips']:.0f}/{sbs['threshold']:.0f} fps, "
        f"GRID end to end {gsbs['lips']:.0f}/{gsbs['threshold']:.0f} fps | {sweep_text} | 1080p end to end +{100 * over_1080:.1f}% over decoding | GRID end "
        f"to end {grid_fps:.0f} fps (+{100 * over_grid:.1f}%) | load {load[0]:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
