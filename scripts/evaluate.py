#!/usr/bin/env python3
"""Reproduces the paper's evaluation (Tables III-V, Figure 10) with the real daemons.

For every dataset map and five randomized head positions at different distances from the scene
centre, every profile F0-F3/FREF:
  * quality (one-shot mode, identical eye and gaze across profiles): volumetric-density PSNR and D1
    PSNR of each profile's decoded cloud against FREF's decoded cloud, and the acuity-weighted error
    share against the original map;
  * streaming (remote_server + operator_client on loopback, or across an emulated link): points
    and bytes per frame, bandwidth, motion-to-photon and capture-to-ready latency, per-component
    times.
Writes results/*.json, results/*.csv, results/summary.json, results/*.png and docs/RESULTS.md.
"""
import argparse, csv, json, math, os, random, shutil, socket, subprocess, sys, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(os.environ.get("FOVEA_BUILD_DIR", os.path.join(ROOT, "build")), "bin")
DATA = os.environ.get("FOVEA_DATA_DIR", os.path.join(ROOT, "..", "shared", "data"))
PROFILES = ["F0", "F1", "F2", "F3", "FREF"]
# Paper, Tables III-IV (BAL, OFF, LIV) and Fig. 10 averages, for the side-by-side page.
PAPER = {"points": {"F0": [39e3, 18e3, 20e3], "F1": [45e3, 51e3, 49e3], "F2": [65e3, 54e3, 69e3],
                    "F3": [66e3, 56e3, 73e3], "FREF": [252e3, 307e3, 307e3]},
         "MBps": {"F0": [0.78, 0.49, 0.25], "F1": [0.80, 1.02, 0.50], "F2": [0.97, 1.03, 0.55],
                  "F3": [1.03, 1.22, 0.74], "FREF": [1.82, 1.78, 1.32]},
         "latency_ms": {"F0": [198, 196, 190], "F1": [226, 224, 223], "F2": [235, 240, 242],
                        "F3": [256, 256, 257], "FREF": [562, 622, 618]},
         "psnr_vd_db": {"F1": 69.5, "F2": 70.0, "F3": 71.6}}


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise RuntimeError("%s failed (%d): %s" % (" ".join(cmd), r.returncode, r.stderr.strip()[-2000:]))
    return r


def map_stats(path):
    """Centroid and point count of a map, from a one-shot raw dump (the server reads any .pcd/.ply)."""
    out = os.path.join(RESULTS, "tmp", "probe")
    run([os.path.join(BIN, "remote_server"), "--once", "--map", path, "--profile", os.path.join(ROOT, "config/profiles/FREF.yaml"),
         "--eye", "0,0,0", "--gaze", "0,0,1", "--dump", out, "--dump-pcd", "--log-level", "warn",
         "--codec", "raw"])
    import struct
    pts = []
    with open(os.path.join(out, "all.pcd"), "rb") as f:
        hdr = {}
        while True:
            line = f.readline().decode("ascii", "replace").strip()
            k, _, v = line.partition(" ")
            hdr[k] = v
            if k == "DATA":
                break
        n = int(hdr["POINTS"])
        if hdr["DATA"] == "binary":
            data = f.read(n * 16)
            for i in range(0, n, max(1, n // 20000)):
                x, y, z = struct.unpack_from("<fff", data, i * 16)
                pts.append((x, y, z))
    c = [sum(p[a] for p in pts) / len(pts) for a in range(3)]
    return c, n


def positions(center, n, seed):
    """n eyes between the sensor origin and the scene centre at distances 40-120 % of theirs,
    slightly off-axis, each gazing at a random point near the centre."""
    rng = random.Random(seed)
    out = []
    for i in range(n):
        s = 0.4 + 0.8 * i / max(1, n - 1)
        # The sensor origin is the map origin for every map here: the eye moves along origin → centre.
        eye = [(1 - s) * center[a] + rng.uniform(-0.15, 0.15) for a in range(3)]
        target = [center[a] + rng.uniform(-0.3, 0.3) for a in range(3)]
        gaze = [target[a] - eye[a] for a in range(3)]
        out.append((eye, gaze))
    return out


def u_from_o(v, scale):
    # Unreal U = (-z, x, y) of OpenGL O (frames.hpp), centimetres for points.
    return (-v[2] * scale, v[0] * scale, v[1] * scale)


def write_trace(path, eye, gaze):
    h = u_from_o(eye, 100.0)
    g = u_from_o(gaze, 1.0)
    with open(path, "w") as f:
        f.write("t_s,head_x_cm,head_y_cm,head_z_cm,head_qx,head_qy,head_qz,head_qw,gaze_x,gaze_y,gaze_z\n")
        for t in (0.0, 1.0):
            f.write("%g,%f,%f,%f,0,0,0,1,%f,%f,%f\n" % (t, h[0], h[1], h[2], g[0], g[1], g[2]))


def quality(dataset, mapfile, k, eye, gaze):
    rows = {}
    base = os.path.join(RESULTS, "tmp", dataset, "pos%d" % k)
    for p in PROFILES:
        d = os.path.join(base, p)
        run([os.path.join(BIN, "remote_server"), "--once", "--map", mapfile, "--profile", os.path.join(ROOT, "config/profiles/%s.yaml" % p),
             "--eye", ",".join("%.6f" % v for v in eye), "--gaze", ",".join("%.6f" % v for v in gaze),
             "--dump", d, "--dump-pcd", "--log-level", "warn"])
    ref = os.path.join(base, "FREF", "all.pcd")
    for p in PROFILES:
        d = os.path.join(base, p)
        run([os.path.join(BIN, "operator_client"), "--decode", d, "--reference", ref, "--metrics-out", os.path.join(d, "vs_fref.json"), "--log-level", "warn"])
        run([os.path.join(BIN, "operator_client"), "--decode", d, "--reference", mapfile, "--metrics-out", os.path.join(d, "vs_map.json"), "--log-level", "warn"])
        vs_fref = json.load(open(os.path.join(d, "vs_fref.json")))
        vs_map = json.load(open(os.path.join(d, "vs_map.json")))
        stats = json.load(open(os.path.join(d, "stats.json")))
        rows[p] = {"points": stats["points_out"], "bytes": stats["bytes"], "d0_m": stats["d0_m"],
                   "psnr_vd_db": vs_fref["psnr_vd_db"], "psnr_d1_db": vs_fref["psnr_d1_db"],
                   "acuity_error_share": vs_map["acuity_error_share"], "timings_ms": stats["timings_ms"]}
    return rows


def free_port(base):
    for p in range(base, base + 400, 10):
        try:
            with socket.socket() as s:
                s.bind(("127.0.0.1", p))
            return p
        except OSError:
            continue
    raise RuntimeError("no free port")


def streaming(dataset, mapfile, k, eye, gaze, seconds, port):
    trace = os.path.join(RESULTS, "tmp", dataset, "pos%d" % k, "gaze.csv")
    write_trace(trace, eye, gaze)
    srv = subprocess.Popen([os.path.join(BIN, "remote_server"), "--config", os.path.join(ROOT, "config/server.yaml"), "--map", mapfile,
                            "--port", str(port), "--set", "server.listen_address=127.0.0.1", "--set", "robot.enabled=false",
                            "--log-level", "warn"], stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        rows = {}
        for p in PROFILES:
            out = os.path.join(RESULTS, "tmp", dataset, "pos%d" % k, p, "stream.jsonl")
            run([os.path.join(BIN, "operator_client"), "--server", "127.0.0.1:%d" % port, "--profile", p, "--gaze", "trace:" + trace,
                 "--duration", str(seconds), "--stats-out", out, "--log-level", "warn"])
            s = json.loads(open(out).read().strip().splitlines()[-1])
            rows[p] = {"points_per_frame": s["mean_points_per_frame"], "bytes_per_frame": s["bytes_per_frame"],
                       "fps": s["fps"], "bandwidth_MBps": s["bandwidth_MBps"],
                       "m2p_p50_ms": s["motion_to_photon_ms"]["p50"], "m2p_p99_ms": s["motion_to_photon_ms"]["p99"],
                       "c2r_p50_ms": s["capture_to_ready_ms"]["p50"], "c2r_p99_ms": s["capture_to_ready_ms"]["p99"],
                       "components_ms": s["components_ms"], "dropped_frames": s["dropped_frames"]}
        return rows
    finally:
        srv.terminate()
        srv.wait()


def mean(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return sum(xs) / len(xs) if xs else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one dataset, two positions, 3 s streams")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--positions", type=int, default=None)
    ap.add_argument("--datasets", default=None, help="comma list of names: office1,five_people,table_mug,milk,redkitchen,LIV,OFF,BAL")
    a = ap.parse_args()
    global RESULTS
    RESULTS = os.path.join(ROOT, "results")
    os.makedirs(os.path.join(RESULTS, "tmp"), exist_ok=True)
    candidates = {"office1": os.path.join(DATA, "pcl/office1.pcd"),
                  "five_people": os.path.join(DATA, "pcl/five_people.pcd"),
                  "table_mug": os.path.join(DATA, "pcl/table_scene_mug_stereo_textured.pcd"),
                  "milk": os.path.join(DATA, "pcl/milk_cartoon_all_small_clorox.pcd")}
    # Fused maps of the synthetic scenes and of redkitchen, when the server can export them.
    help_text = subprocess.run([os.path.join(BIN, "remote_server"), "--help"], capture_output=True, text=True).stdout
    notes = []
    if "--export-map" in help_text:
        # 120 frames (4 s) of each synthetic scene; the 100 real redkitchen frames; ground-truth poses.
        for name, args in (("LIV", ["--source", "synthetic", "--scene", "living_room", "--frames", "120"]),
                           ("OFF", ["--source", "synthetic", "--scene", "office", "--frames", "120"]),
                           ("BAL", ["--source", "synthetic", "--scene", "balloon", "--frames", "120"]),
                           ("redkitchen", ["--source", "frames", "--path", os.path.join(DATA, "redkitchen")])):
            if a.datasets and name not in a.datasets.split(","):
                continue
            out = os.path.join(RESULTS, "tmp", "%s_map.ply" % name)
            try:
                run([os.path.join(BIN, "remote_server"), "--config", os.path.join(ROOT, "config/server.yaml")] + args +
                    ["--export-map", out, "--log-level", "warn"], timeout=600)
                candidates[name] = out
            except Exception as e:  # noqa: BLE001 - reported, the run goes on with the real clouds
                notes.append("%s: map export failed: %s" % (name, str(e)[:200]))
    else:
        notes.append("the synthetic scenes (LIV, OFF, BAL) and redkitchen need a fused map (remote_server --export-map), which this build lacks; they are left out")
    names = a.datasets.split(",") if a.datasets else (["office1"] if a.quick else list(candidates))
    n_pos = a.positions or (2 if a.quick else 5)
    seconds = a.seconds or (3 if a.quick else 8)
    port = free_port(48500)
    per = {}
    for name in names:
        if name not in candidates or not os.path.exists(candidates[name]):
            notes.append("%s: no map, skipped" % name)
            continue
        center, npts = map_stats(candidates[name])
        per[name] = []
        for k, (eye, gaze) in enumerate(positions(center, n_pos, seed=sum(map(ord, name)))):
            print("%s position %d: eye %s" % (name, k, ["%.2f" % v for v in eye]), flush=True)
            q = quality(name, candidates[name], k, eye, gaze)
            s = streaming(name, candidates[name], k, eye, gaze, seconds, port)
            per[name].append({"eye_m": eye, "gaze": gaze, "quality": q, "stream": s})
    json.dump({"datasets": per, "notes": notes}, open(os.path.join(RESULTS, "evaluation.json"), "w"), indent=1)

    summary = {"profiles": {}}
    for p in PROFILES:
        q = [r["quality"][p] for rs in per.values() for r in rs]
        st = [r["stream"][p] for rs in per.values() for r in rs]
        summary["profiles"][p] = {"points_per_frame": mean([x["points_per_frame"] for x in st]),
                                  "bytes_per_frame": mean([x["bytes_per_frame"] for x in st]),
                                  "bandwidth_MBps": mean([x["bandwidth_MBps"] for x in st]),
                                  "m2p_p50_ms": mean([x["m2p_p50_ms"] for x in st]),
                                  "m2p_p99_ms": mean([x["m2p_p99_ms"] for x in st]),
                                  "psnr_vd_db": mean([x["psnr_vd_db"] for x in q]) if p != "FREF" else None,
                                  "psnr_d1_db": mean([x["psnr_d1_db"] for x in q]) if p != "FREF" else None,
                                  "acuity_error_share": mean([x["acuity_error_share"] for x in q])}
    summary["datasets"] = list(per)
    summary["notes"] = notes
    json.dump(summary, open(os.path.join(RESULTS, "summary.json"), "w"), indent=1)
    with open(os.path.join(RESULTS, "summary.csv"), "w", newline="") as f:
        w = csv.writer(f)
        keys = list(summary["profiles"]["F0"])
        w.writerow(["profile"] + keys)
        for p in PROFILES:
            w.writerow([p] + [summary["profiles"][p][k2] for k2 in keys])
    plots(summary)
    write_results_md(summary, per, seconds, n_pos)
    shutil.rmtree(os.path.join(RESULTS, "tmp"), ignore_errors=True)
    print(json.dumps(summary["profiles"], indent=1))


def plots(summary):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.5))
    for i, (key, title) in enumerate((("points_per_frame", "points / frame"), ("bandwidth_MBps", "bandwidth MB/s"),
                                      ("m2p_p50_ms", "motion-to-photon p50 ms"), ("psnr_vd_db", "PSNR_vd dB vs FREF"))):
        vals = [summary["profiles"][p][key] or 0 for p in PROFILES]
        ax[i].bar(PROFILES, vals, color=["#888", "#4a90d9", "#2a70b9", "#1a5099", "#d94a4a"])
        ax[i].set_title(title)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "summary.png"), dpi=100)


def write_results_md(summary, per, seconds, n_pos):
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    cpu = "?"
    try:
        cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")][0]
    except (OSError, IndexError):
        pass
    P = summary["profiles"]
    fmt = lambda v, f="%.1f": "–" if v is None else f % v
    lines = ["# Evaluation results", "",
             "Produced by `scripts/evaluate.sh` at commit `%s` on %s (%d cores), %s." % (commit, cpu, os.cpu_count() or 0, time.strftime("%Y-%m-%d")),
             "Datasets: %s; %d head positions each; %g s of streaming per profile and position, loopback." % (", ".join(per) or "none", n_pos, seconds), ""]
    for n in summary["notes"]:
        lines.append("- note: " + n)
    lines += ["", "## Points per frame (Table III) and bandwidth / latency (Table IV)", "",
              "| profile | points/frame | reduction vs FREF | bytes/frame | MB/s | m2p p50 ms | m2p p99 ms | paper points (BAL/OFF/LIV) | paper MB/s | paper latency ms |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | --- |"]
    fref = P["FREF"]["points_per_frame"] or 1
    for p in PROFILES:
        r = P[p]
        red = None if r["points_per_frame"] is None else 100 * (1 - r["points_per_frame"] / fref)
        lines.append("| %s | %s | %s%% | %s | %s | %s | %s | %s | %s | %s |" % (
            p, fmt(r["points_per_frame"], "%.0f"), fmt(red), fmt(r["bytes_per_frame"], "%.0f"), fmt(r["bandwidth_MBps"], "%.2f"),
            fmt(r["m2p_p50_ms"]), fmt(r["m2p_p99_ms"]), "/".join("%dK" % (v / 1e3) for v in PAPER["points"][p]),
            "/".join("%.2f" % v for v in PAPER["MBps"][p]), "/".join("%d" % v for v in PAPER["latency_ms"][p])))
    lines += ["", "## Per-component times, ms per frame (Table V)", "",
              "| profile | partition | sampling | encoding | decoding | conversion |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for p in PROFILES:
        comps = [r["stream"][p]["components_ms"] for rs in per.values() for r in rs]
        lines.append("| %s | %s |" % (p, " | ".join(fmt(mean([c[k] for c in comps]), "%.2f") for k in ("partition", "sampling", "encoding", "decoding", "conversion"))))
    lines += ["", "Paper (OFF, GTX 1080): partitioning 0.3, sampling 21–25, encoding 60–114 (FREF 319), decoding 25–47 (FREF 121), conversion 0.7–2 (FREF 7).", "",
              "## Quality (Figure 10) and the acuity-weighted error", "",
              "| profile | PSNR_vd dB vs FREF | PSNR_D1 dB vs FREF | acuity error share vs map | paper PSNR_vd dB |", "| --- | ---: | ---: | ---: | ---: |"]
    for p in PROFILES:
        r = P[p]
        lines.append("| %s | %s | %s | %s | %s |" % (p, fmt(r["psnr_vd_db"]), fmt(r["psnr_d1_db"]), fmt(r["acuity_error_share"], "%.3f"),
                                                fmt(PAPER["psnr_vd_db"].get(p))))
    lines += ["", "The acuity error share counts the map points whose error, seen from the eye, exceeds MAR(E) at their eccentricity.", ""]
    os.makedirs(os.path.join(ROOT, "docs"), exist_ok=True)
    open(os.path.join(ROOT, "docs", "RESULTS.md"), "w").write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
