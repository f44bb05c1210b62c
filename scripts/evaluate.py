#!/usr/bin/env python3
"""Reproduces the paper's evaluation (Tables III-V, Figure 10) with the real daemons.

For every dataset map and N randomized head positions at different distances from the scene centre,
every profile F0-F3/FREF:
  * quality (one-shot mode, identical eye and gaze across profiles): volumetric-density PSNR and D1
    PSNR of each profile's decoded cloud against FREF's decoded cloud, and the acuity-weighted error
    share against the original map;
  * streaming (remote_server + operator_client, static map, constant gaze) under every network
    condition: loopback, and links between two network namespaces emulated by scripts/netlink.sh
    (rate, one-way delay, loss): points and bytes per frame, bandwidth (the client's count checked
    against the kernel's socket counters and, on emulated links, the interface counters),
    motion-to-photon and capture-to-ready latency; F2 and F3 once more with rate control
    (stream.rate_control: auto, docs/RATE.md): the quality level and the share of complete frames;
  * a live pass (loopback) for datasets the server can capture and fuse itself: every profile
    streamed from the live surfel map, for Table V's per-component times (read, fusion, ray cast,
    partition, sampling, encoding, decoding, conversion).
Writes results/evaluation.json, runs.csv, quality.csv, summary.json, summary.csv, *.png and the
results page (docs/RESULTS.md for a full run, results/RESULTS.md for --quick).
"""
import argparse, csv, json, math, os, random, shlex, shutil, socket, struct, subprocess, sys, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(os.environ.get("FOVEA_BUILD_DIR", os.path.join(ROOT, "build")), "bin")
DATA = os.environ.get("FOVEA_DATA_DIR", os.path.join(ROOT, "..", "shared", "data"))
PROFILES = ["F0", "F1", "F2", "F3", "FREF"]
# name: (rate Mbit/s, one-way delay ms, loss %), None = loopback on this host.
CONDITIONS = {"loopback": None, "100mbit_10ms": (100, 10, 0.0), "20mbit_20ms_0.1loss": (20, 20, 0.1)}
# Paper, Tables III-IV (BAL, OFF, LIV), Table V (OFF) and Fig. 10 averages, for the side-by-side page.
PAPER = {"points": {"F0": [39e3, 18e3, 20e3], "F1": [45e3, 51e3, 49e3], "F2": [65e3, 54e3, 69e3],
                    "F3": [66e3, 56e3, 73e3], "FREF": [252e3, 307e3, 307e3]},
         "MBps": {"F0": [0.78, 0.49, 0.25], "F1": [0.80, 1.02, 0.50], "F2": [0.97, 1.03, 0.55],
                  "F3": [1.03, 1.22, 0.74], "FREF": [1.82, 1.78, 1.32]},
         "latency_ms": {"F0": [198, 196, 190], "F1": [226, 224, 223], "F2": [235, 240, 242],
                        "F3": [256, 256, 257], "FREF": [562, 622, 618]},
         "psnr_vd_db": {"F1": 69.5, "F2": 70.0, "F3": 71.6}}
# Scenes the server can capture and fuse itself: a fused map for the static passes, a live pass.
LIVE = {"LIV": ["--source", "synthetic", "--scene", "living_room"],
        "OFF": ["--source", "synthetic", "--scene", "office"],
        "BAL": ["--source", "synthetic", "--scene", "balloon"],
        "redkitchen": ["--source", "frames", "--path", os.path.join(DATA, "redkitchen")]}
# The live pass's own arguments: the real frames are tracked (ICP) and played once (a loop would
# move the camera from the last frame back to the first in one step, which tracking loses: there is
# no global relocalizer), the synthetic scenes take the renderer's poses; every source is paced at
# its frame rate (source.realtime), so the server skips frames when fusion falls behind.
LIVE_PASS = {"redkitchen": ["--track", "icp"]}
PAPER_TABLE_V = "Paper (OFF, GTX 1080): partitioning 0.3, sampling 21–25, encoding 60–114 (FREF 319), decoding 25–47 (FREF 121), conversion 0.7–2 (FREF 7)."
KINECT = {"office1": "pcl/office1.pcd", "five_people": "pcl/five_people.pcd",
          "table_mug": "pcl/table_scene_mug_stereo_textured.pcd", "milk": "pcl/milk_cartoon_all_small_clorox.pcd"}
# Streamed a second time under every condition with stream.rate_control: auto (row "F2 auto", ...).
RATE_PROFILES = ["F2", "F3"]
RATE_ROWS = [p + " auto" for p in RATE_PROFILES]
COMPONENTS = ["read", "fusion", "ray_cast", "partition", "sampling", "encoding", "decoding", "conversion"]


class Unavailable(Exception):
    """A condition this machine cannot provide (no root, no namespaces, no emulator)."""


def log(*a):
    print("[%s]" % time.strftime("%H:%M:%S"), *a, flush=True)


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise RuntimeError("%s failed (%d): %s" % (" ".join(cmd), r.returncode, r.stderr.strip()[-2000:]))
    return r


def exe(name):
    return os.path.join(BIN, name)


def profile_yaml(p):
    return os.path.join(ROOT, "config/profiles/%s.yaml" % p)


def map_stats(path, tmp):
    """Centroid and point count of a map, from a one-shot raw dump (the server reads any .pcd/.ply)."""
    out = os.path.join(tmp, "probe")
    run([exe("remote_server"), "--once", "--map", path, "--profile", profile_yaml("FREF"), "--eye", "0,0,0",
         "--gaze", "0,0,1", "--dump", out, "--dump-pcd", "--log-level", "warn", "--codec", "raw"])
    with open(os.path.join(out, "all.pcd"), "rb") as f:
        hdr = {}
        while True:
            k, _, v = f.readline().decode("ascii", "replace").strip().partition(" ")
            hdr[k] = v
            if k == "DATA":
                break
        n = int(hdr["POINTS"])
        data = f.read(n * 16)
    pts = [struct.unpack_from("<fff", data, i * 16) for i in range(0, n, max(1, n // 20000))]
    return [sum(p[a] for p in pts) / len(pts) for a in range(3)], n


def positions(center, n, seed):
    """n head positions at 50-150 % of the sensor origin's distance from the scene centre (the map
    origin is the first camera pose for every map here), each turned a random yaw of up to 25 deg
    about the vertical (y) axis and raised or lowered up to 15 cm, gazing at a random point within
    30 cm of the centre. Deterministic per dataset."""
    rng = random.Random(seed)
    back = [-c for c in center]  # centre -> origin
    dist = max(0.8, math.sqrt(sum(v * v for v in back)))
    out = []
    for i in range(n):
        s = 0.5 + 1.0 * i / max(1, n - 1)
        yaw = math.radians(rng.uniform(-25, 25))
        bx, bz = back[0], back[2]
        rx, rz = bx * math.cos(yaw) + bz * math.sin(yaw), -bx * math.sin(yaw) + bz * math.cos(yaw)
        norm = math.sqrt(rx * rx + back[1] ** 2 + rz * rz) or 1.0
        d = s * dist
        eye = [center[0] + rx / norm * d, center[1] + back[1] / norm * d + rng.uniform(-0.15, 0.15), center[2] + rz / norm * d]
        target = [center[a] + rng.uniform(-0.3, 0.3) for a in range(3)]
        out.append((eye, [target[a] - eye[a] for a in range(3)]))
    return out


def u_from_o(v, scale):
    # Unreal U = (-z, x, y) of OpenGL O (frames.hpp), centimetres for points.
    return (-v[2] * scale, v[0] * scale, v[1] * scale)


def write_trace(path, eye, gaze):
    h, g = u_from_o(eye, 100.0), u_from_o(gaze, 1.0)
    with open(path, "w") as f:
        f.write("t_s,head_x_cm,head_y_cm,head_z_cm,head_qx,head_qy,head_qz,head_qw,gaze_x,gaze_y,gaze_z\n")
        for t in (0.0, 1.0):
            f.write("%g,%f,%f,%f,0,0,0,1,%f,%f,%f\n" % (t, h[0], h[1], h[2], g[0], g[1], g[2]))


def quality(tmp, mapfile, eye, gaze):
    rows = {}
    for p in PROFILES:
        run([exe("remote_server"), "--once", "--map", mapfile, "--profile", profile_yaml(p),
             "--eye", ",".join("%.6f" % v for v in eye), "--gaze", ",".join("%.6f" % v for v in gaze),
             "--dump", os.path.join(tmp, p), "--dump-pcd", "--log-level", "warn"])
    ref = os.path.join(tmp, "FREF", "all.pcd")
    for p in PROFILES:
        d = os.path.join(tmp, p)
        run([exe("operator_client"), "--decode", d, "--reference", ref, "--metrics-out", os.path.join(d, "vs_fref.json"), "--log-level", "warn"])
        run([exe("operator_client"), "--decode", d, "--reference", mapfile, "--metrics-out", os.path.join(d, "vs_map.json"), "--log-level", "warn"])
        vs_fref = json.load(open(os.path.join(d, "vs_fref.json")))
        vs_map = json.load(open(os.path.join(d, "vs_map.json")))
        stats = json.load(open(os.path.join(d, "stats.json")))
        rows[p] = {"points": stats["points_out"], "bytes": stats["bytes"], "d0_m": stats["d0_m"],
                   "psnr_vd_db": vs_fref["psnr_vd_db"] if p != "FREF" else None,
                   "psnr_d1_db": vs_fref["psnr_d1_db"] if p != "FREF" else None,
                   "acuity_error_share": vs_map["acuity_error_share"]}
    return rows


def sampling_compare(results, names, n_pos, tiles):
    """Exact vs lod sampling (pipeline.sampling, docs/LOD.md) in one-shot mode: per map, head position
    and profile F0-F3 the same eye and gaze through both, decoded against the map: points, bytes, D1
    PSNR, acuity error share, partition + sampling ms. Maps: the Kinect clouds, and office1 tiled
    N x N (fovea_tile_map) for each N in `tiles` (F2 at one position: a 4 M-point one-shot takes
    minutes with its metrics). Writes OUT/sampling_compare.json and .md."""
    tmp = os.path.join(results, "tmp_sampling")
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    maps = [(n, os.path.join(DATA, KINECT[n])) for n in names]
    for t in tiles:
        path = os.path.join(tmp, "office1_%dx%d.pcd" % (t, t))
        run([exe("fovea_tile_map"), os.path.join(DATA, KINECT["office1"]), str(t), path])
        maps.append(("office1 %dx%d" % (t, t), path))
    rows = []
    for name, path in maps:
        center, npts = map_stats(path, tmp)
        tiled = name not in KINECT
        for k, (eye, gaze) in enumerate(positions(center, 1 if tiled else n_pos, seed=sum(map(ord, name)))):
            for p in (["F2"] if tiled else ["F0", "F1", "F2", "F3"]):
                row = {"map": name, "map_points": npts, "position": k, "profile": p}
                for mode in ("exact", "lod"):
                    d = os.path.join(tmp, "%s_%d_%s_%s" % (name.replace(" ", "_"), k, p, mode))
                    run([exe("remote_server"), "--once", "--map", path, "--profile", profile_yaml(p),
                         "--eye", ",".join("%.6f" % v for v in eye), "--gaze", ",".join("%.6f" % v for v in gaze),
                         "--dump", d, "--set", "pipeline.sampling=" + mode, "--log-level", "warn"])
                    run([exe("operator_client"), "--decode", d, "--reference", path, "--metrics-out", os.path.join(d, "vs_map.json"),
                         "--log-level", "warn"])
                    st, q = json.load(open(os.path.join(d, "stats.json"))), json.load(open(os.path.join(d, "vs_map.json")))
                    row[mode] = {"points": st["points_out"], "bytes": st["bytes"], "psnr_d1_db": q["psnr_d1_db"],
                                 "acuity_error_share": q["acuity_error_share"],
                                 "part_sel_ms": st["timings_ms"]["partition"] + st["timings_ms"]["sampling"]}
                rows.append(row)
                log("%s pos%d %s: exact %d / lod %d points" % (name, k, p, row["exact"]["points"], row["lod"]["points"]))
    json.dump(rows, open(os.path.join(results, "sampling_compare.json"), "w"), indent=1)
    L = ["| map (points) | profile | points exact / lod | bytes exact / lod | D1 dB exact / lod | acuity error exact / lod | partition + sampling ms exact / lod |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, _ in maps:
        for p in ["F0", "F1", "F2", "F3"]:
            rs = [r for r in rows if r["map"] == name and r["profile"] == p]
            if not rs:
                continue
            m = lambda mode, key: mean([r[mode][key] for r in rs])
            L.append("| %s (%s) | %s | %.0f / %.0f | %.0f / %.0f | %.2f / %.2f | %.4f / %.4f | %.1f / %.1f |" % (
                name, "{:,}".format(rs[0]["map_points"]), p, m("exact", "points"), m("lod", "points"), m("exact", "bytes"),
                m("lod", "bytes"), m("exact", "psnr_d1_db"), m("lod", "psnr_d1_db"), m("exact", "acuity_error_share"),
                m("lod", "acuity_error_share"), m("exact", "part_sel_ms"), m("lod", "part_sel_ms")))
    L += ["", "Means over %d head position(s) per Kinect map, one for the tiled maps (evaluate.py's positions); one-shot "
              "mode, so the times are one cold frame each and the lod time excludes building the multi-resolution map." % n_pos]
    open(os.path.join(results, "sampling_compare.md"), "w").write("\n".join(L) + "\n")
    print("\n".join(L))


def free_port(base):
    for p in range(base, base + 400, 10):
        try:
            with socket.socket() as s:
                s.bind(("127.0.0.1", p))
            return p
        except OSError:
            continue
    raise RuntimeError("no free port")


class Link:
    """Loopback (spec None) or an emulated link between two namespaces (scripts/netlink.sh)."""

    def __init__(self, name, spec):
        self.name, self.spec, self.env = name, spec, None

    def __enter__(self):
        if self.spec is None:
            self.mode, self.server_ip = "loopback", "127.0.0.1"
            return self
        script = os.path.join(ROOT, "scripts", "netlink.sh")
        if os.geteuid() != 0:
            raise Unavailable("needs root for network namespaces")
        if not os.path.exists(script):
            raise Unavailable("scripts/netlink.sh is missing")
        self.tag = "fev%d" % (os.getpid() % 10000)
        r = subprocess.run(["bash", script, "up", self.tag] + [str(v) for v in self.spec], capture_output=True, text=True)
        if r.returncode != 0:
            subprocess.run(["bash", script, "down", self.tag], capture_output=True)
            raise Unavailable("netlink.sh up failed: %s" % (r.stderr.strip() or r.stdout.strip())[-300:])
        env = {}
        for line in r.stdout.splitlines():
            for tok in shlex.split(line):
                if "=" in tok:
                    k, _, v = tok.partition("=")
                    env[k] = v
        missing = [k for k in ("NS_S", "NS_C", "S_IP") if k not in env]
        if missing:
            self.__exit__(None, None, None)
            raise Unavailable("netlink.sh printed no %s" % ",".join(missing))
        self.env, self.server_ip, self.mode = env, env["S_IP"], env.get("MODE", "emulated")
        return self

    def __exit__(self, *exc):
        if self.env is not None:
            subprocess.run(["bash", os.path.join(ROOT, "scripts", "netlink.sh"), "down", self.tag], capture_output=True)
            self.env = None

    def server_prefix(self):
        return [] if self.env is None else ["ip", "netns", "exec", self.env["NS_S"]]

    def client_prefix(self):
        return [] if self.env is None else ["ip", "netns", "exec", self.env["NS_C"]]

    def client_rx_bytes(self):
        """Bytes received on the operator namespace's interfaces (link level, with TCP/IP headers)."""
        if self.env is None:
            return None
        r = run(self.client_prefix() + ["cat", "/proc/net/dev"])
        total = 0
        for line in r.stdout.splitlines()[2:]:
            dev, _, rest = line.partition(":")
            if dev.strip() != "lo":
                total += int(rest.split()[0])
        return total


class Server:
    def __init__(self, link, args, port, log_path):
        self.link, self.args, self.port, self.log_path = link, args, port, log_path

    def __enter__(self):
        listen = "0.0.0.0" if self.link.env else "127.0.0.1"
        self.logf = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.link.server_prefix() + [exe("remote_server"), "--config", os.path.join(ROOT, "config/server.yaml")] +
                                     self.args + ["--port", str(self.port), "--set", "server.listen_address=" + listen,
                                                  # the emulated link joins two namespaces of this machine only
                                                  "--set", "server.allow_unauthenticated_remote=true",
                                                  "--set", "robot.enabled=false", "--log-level", "warn"],
                                     stdout=self.logf, stderr=subprocess.STDOUT)
        probe = "import socket,sys\ntry: socket.create_connection((sys.argv[1], int(sys.argv[2])), 0.5).close()\nexcept OSError: sys.exit(1)"
        for _ in range(150):
            if self.proc.poll() is not None:
                raise RuntimeError("remote_server exited (%d): see %s" % (self.proc.returncode, self.log_path))
            if subprocess.run(self.link.client_prefix() + ["/usr/bin/python3", "-c", probe, self.link.server_ip, str(self.port)]).returncode == 0:
                return self
            time.sleep(0.1)
        raise RuntimeError("remote_server did not listen on port %d" % self.port)

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.logf.close()


def stream(link, port, profile, trace, frames, seconds, out):
    rx0 = link.client_rx_bytes()
    run(link.client_prefix() + [exe("operator_client"), "--server", "%s:%d" % (link.server_ip, port), "--profile", profile,
                                "--gaze", "trace:" + trace, "--frames", str(frames), "--duration", str(seconds), "--stats-out", out,
                                # The handoff to a game engine is on, so Table V's conversion (Eq. 3 into its textures) is measured.
                                "--handoff", "shm:fovea_eval_%d_%d" % (os.getpid(), port), "--log-level", "warn"])
    rx1 = link.client_rx_bytes()
    s = json.loads(open(out).read().strip().splitlines()[-1])
    if not s.get("summary") or s["frames"] == 0:
        raise RuntimeError("operator_client received no frames (%s)" % out)
    m2p, c2r = s["motion_to_photon_ms"], s["capture_to_ready_ms"]
    # Rates while frames flow (the client's streaming_fps: first to last frame, no set-up time).
    fps = s.get("streaming_fps") or s["fps"]
    return {"frames": s["frames"], "complete_frames": s["complete_frames"], "fps": fps, "points_per_frame": s["mean_points_per_frame"],
            "bytes_per_frame": s["bytes_per_frame"],
            "client_bytes": s["bytes"], "socket_bytes": s.get("socket_bytes"),
            "link_bytes": None if rx0 is None else rx1 - rx0,
            "m2p_mean_ms": m2p.get("mean"), "m2p_p50_ms": m2p["p50"], "m2p_p99_ms": m2p["p99"],
            "c2r_mean_ms": c2r.get("mean"), "c2r_p50_ms": c2r["p50"], "c2r_p99_ms": c2r["p99"],
            "components_ms": s["components_ms"], "dropped_frames": s["dropped_frames"], "late_chunks": s["late_chunks"],
            "quality_level": s.get("mean_quality_level", 0.0), "regions_reused": s.get("regions_reused", 0),
            "live_map": s.get("live_map")}


def derive(r):
    """Figures computed from a run's measurements (kept out of stream() so --from-results redoes them).
    bandwidth: the bytes the client received over the time its frames flowed (the first frame's
    bytes arrive before it is released). Not bytes/frame x fps: on a slow link latest-wins drops
    chunks and a released frame reuses older regions, so frames can flow faster than their bytes."""
    r["bandwidth_MBps"] = r["client_bytes"] * r["fps"] / r["frames"] / 1e6 if r["frames"] and r["fps"] else None
    r["complete_share"] = r["complete_frames"] / r["frames"] if "complete_frames" in r and r["frames"] else None
    return r


def mean(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return sum(xs) / len(xs) if xs else None


STREAM_KEYS = ["points_per_frame", "bytes_per_frame", "bandwidth_MBps", "fps", "m2p_mean_ms", "m2p_p50_ms", "m2p_p99_ms",
               "c2r_mean_ms", "c2r_p50_ms", "c2r_p99_ms", "complete_share", "quality_level"]


def aggregate(per, cond):
    """Per profile: streaming means over every dataset and position of `cond`, quality means."""
    out = {}
    for p in PROFILES:
        q = [pos["quality"][p] for d in per.values() for pos in d["positions"]]
        st = [pos["stream"][cond][p] for d in per.values() for pos in d["positions"] if cond in pos["stream"]]
        row = {k: mean([x[k] for x in st]) for k in STREAM_KEYS}
        row.update({"psnr_vd_db": mean([x["psnr_vd_db"] for x in q]), "psnr_d1_db": mean([x["psnr_d1_db"] for x in q]),
                    "acuity_error_share": mean([x["acuity_error_share"] for x in q]), "runs": len(st)})
        ratios = [x["socket_bytes"] / x["client_bytes"] for x in st if x.get("socket_bytes") and x["client_bytes"]]
        row["socket_to_client_bytes"] = mean(ratios)
        # Interface bytes (with TCP/IP headers, both directions' ACKs excluded: receive side only).
        row["link_to_socket_bytes"] = mean([x["link_bytes"] / x["socket_bytes"] for x in st if x.get("link_bytes") and x.get("socket_bytes")])
        out[p] = row
    return out


def aggregate_rate(per, cond):
    """Per profile of RATE_PROFILES: the streaming means without (off) and with rate control (auto)."""
    out = {}
    for p in RATE_PROFILES:
        out[p] = {}
        for mode, key in (("off", p), ("auto", p + " auto")):
            st = [pos["stream"][cond][key] for d in per.values() for pos in d["positions"] if key in pos["stream"].get(cond, {})]
            if st:
                out[p][mode] = {k: mean([x.get(k) for x in st]) for k in STREAM_KEYS}
                out[p][mode]["runs"] = len(st)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="LIV only (60 fused frames), one position, loopback + the 20 Mbit link, 40 frames a run")
    ap.add_argument("--frames", type=int, default=None, help="frames streamed per profile, position and condition (default 90, quick 40)")
    ap.add_argument("--seconds", type=float, default=None, help="at most this long for those frames (default 12, quick 5): a slow profile gets fewer")
    ap.add_argument("--positions", type=int, default=None, help="head positions per dataset (default 5, quick 1)")
    ap.add_argument("--datasets", default=None, help="comma list of: LIV,OFF,BAL,redkitchen,office1,five_people,table_mug,milk "
                                                      "(default LIV,OFF,BAL,redkitchen,office1; quick LIV)")
    ap.add_argument("--conditions", default=None, help="comma list of: %s (default all; quick loopback,20mbit_20ms_0.1loss)" % ",".join(CONDITIONS))
    ap.add_argument("--out", default=os.path.join(ROOT, "results"), help="results folder (made if missing)")
    ap.add_argument("--sampling-compare", action="store_true",
                    help="only exact vs lod sampling (one-shot, F0-F3; --datasets from the Kinect clouds, default office1; "
                         "plus office1 tiled 2x2 and 4x4): OUT/sampling_compare.{json,md}")
    ap.add_argument("--live-only", action="store_true", help="only the live pass (Table V and the live map's figures) of the datasets "
                    "the server captures itself, written into the Table V section of docs/RESULTS.md in place")
    ap.add_argument("--from-results", action="store_true", help="measure nothing: rewrite the summary, CSVs, plots and page from OUT/evaluation.json")
    a = ap.parse_args()
    if a.from_results:
        return report(os.path.abspath(a.out), json.load(open(os.path.join(os.path.abspath(a.out), "evaluation.json"))))
    if a.sampling_compare:
        names = a.datasets.split(",") if a.datasets else ["office1"]
        for n in names:
            if n not in KINECT:
                sys.exit("evaluate: --sampling-compare takes the Kinect clouds (%s), not '%s'" % (", ".join(KINECT), n))
        os.makedirs(os.path.abspath(a.out), exist_ok=True)
        return sampling_compare(os.path.abspath(a.out), names, a.positions or 3, [2, 4])
    started = time.time()
    names = a.datasets.split(",") if a.datasets else (["LIV"] if a.quick else ["LIV", "OFF", "BAL", "redkitchen", "office1"])
    if a.live_only:
        return live_only(a, names)
    conds = a.conditions.split(",") if a.conditions else (["loopback", "20mbit_20ms_0.1loss"] if a.quick else list(CONDITIONS))
    for c in conds:
        if c not in CONDITIONS:
            sys.exit("evaluate: unknown condition '%s' (known: %s)" % (c, ", ".join(CONDITIONS)))
    for n in names:
        if n not in LIVE and n not in KINECT:
            sys.exit("evaluate: unknown dataset '%s' (known: %s)" % (n, ", ".join(list(LIVE) + list(KINECT))))
    n_pos = a.positions or (1 if a.quick else 5)
    frames = a.frames or (40 if a.quick else 90)
    seconds = a.seconds or (5 if a.quick else 12)
    fused_frames = 60 if a.quick else 120
    results = os.path.abspath(a.out)
    tmp = os.path.join(results, "tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    notes, per = [], {}

    # Maps: the Kinect clouds as they are; the scenes fused by the server itself with ground-truth
    # poses (the synthetic scenes for fused_frames frames, redkitchen's 100 real frames).
    for name in names:
        if name in KINECT:
            path = os.path.join(DATA, KINECT[name])
            if not os.path.exists(path):
                sys.exit("evaluate: %s: missing %s" % (name, path))
        else:
            path = os.path.join(tmp, "%s_map.ply" % name)
            extra = ["--frames", str(fused_frames)] if LIVE[name][1] == "synthetic" else []
            log("%s: fusing a map" % name)
            t0 = time.time()
            run([exe("remote_server"), "--config", os.path.join(ROOT, "config/server.yaml")] + LIVE[name] + extra +
                ["--export-map", path, "--log-level", "warn"], timeout=900)
            notes.append("%s: map fused by remote_server --export-map in %.0f s" % (name, time.time() - t0))
        center, npts = map_stats(path, tmp)
        per[name] = {"map": path, "map_points": npts, "center_m": center, "positions": []}
        for k, (eye, gaze) in enumerate(positions(center, n_pos, seed=sum(map(ord, name)))):
            d = os.path.join(tmp, name, "pos%d" % k)
            os.makedirs(d)
            write_trace(os.path.join(d, "gaze.csv"), eye, gaze)
            log("%s position %d: eye %s, %.2f m from the centre; quality" % (name, k, ["%.2f" % v for v in eye],
                                                                             math.dist(eye, center)))
            per[name]["positions"].append({"eye_m": eye, "gaze": gaze, "distance_m": math.dist(eye, center),
                                           "quality": quality(d, path, eye, gaze), "stream": {}})

    # Streaming: one server per dataset and condition, every position and profile through it.
    modes = {}
    for cond in conds:
        try:
            with Link(cond, CONDITIONS[cond]) as link:
                modes[cond] = link.mode
                port = free_port(29400) if link.env is None else 29400
                for name in names:
                    with Server(link, ["--map", per[name]["map"]], port, os.path.join(tmp, "server_%s_%s.log" % (name, cond))):
                        for k, pos in enumerate(per[name]["positions"]):
                            d = os.path.join(tmp, name, "pos%d" % k)
                            log("%s position %d, %s: streaming" % (name, k, cond))
                            pos["stream"][cond] = {p: stream(link, port, p, os.path.join(d, "gaze.csv"), frames, seconds,
                                                             os.path.join(d, "%s_%s.jsonl" % (p, cond))) for p in PROFILES}
                    # Rate control: one more server, the same positions, the level and complete share.
                    with Server(link, ["--map", per[name]["map"], "--set", "stream.rate_control=auto"], port,
                                os.path.join(tmp, "server_%s_%s_auto.log" % (name, cond))):
                        for k, pos in enumerate(per[name]["positions"]):
                            d = os.path.join(tmp, name, "pos%d" % k)
                            log("%s position %d, %s: streaming with rate control" % (name, k, cond))
                            for p in RATE_PROFILES:
                                pos["stream"][cond][p + " auto"] = stream(link, port, p, os.path.join(d, "gaze.csv"), frames, seconds,
                                                                          os.path.join(d, "%s_%s_auto.jsonl" % (p, cond)))
        except Unavailable as e:
            notes.append("condition %s not run: %s" % (cond, e))
            log("condition %s not run: %s" % (cond, e))
    conds = [c for c in conds if c in modes]

    load0 = os.getloadavg()[0]
    live = live_pass(names, tmp, frames, seconds)
    load = load_text(load0, os.getloadavg()[0])

    ev = {"datasets": per, "live": live, "load": load, "notes": notes, "modes": modes, "conditions": conds, "frames": frames,
          "seconds": seconds, "positions": n_pos, "quick": a.quick, "duration_s": time.time() - started,
          "commit": git_commit(),
          "date": time.strftime("%Y-%m-%d")}
    json.dump(ev, open(os.path.join(results, "evaluation.json"), "w"), indent=1)
    shutil.rmtree(tmp, ignore_errors=True)
    report(results, ev)


def live_pass(names, tmp, frames, seconds, profiles=PROFILES):
    """Capture + fusion + foveation + streaming in one server per dataset, loopback, gaze of position 0
    (tmp/NAME/pos0/gaze.csv): each profile streamed in turn. Returns {name: {profile: run}}."""
    live = {}
    with Link("loopback", None) as link:
        port = free_port(29400)
        for name in names:
            if name not in LIVE:
                continue
            icp = "--track" in LIVE_PASS.get(name, [])
            args = LIVE[name] + LIVE_PASS.get(name, []) + (["--set", "source.loop=true"] if LIVE[name][1] == "frames" and not icp else [])
            log("%s: live pass (%s)" % (name, " ".join(args[2:] if LIVE[name][1] == "frames" else args)))
            with Server(link, args, port, os.path.join(tmp, "server_%s_live.log" % name)):
                time.sleep(1.0)  # a few frames fused before the first operator
                d = os.path.join(tmp, name, "pos0")
                live[name] = {p: stream(link, port, p, os.path.join(d, "gaze.csv"), frames, seconds, os.path.join(d, "%s_live.jsonl" % p)) for p in profiles}
    return live


def live_map_lines(live, load):
    """The live map's own figures per dataset, as the server reported them to the F2 operator (or
    the first profile streamed): frames fused and skipped since the server started, read + fusion
    per fused frame and its stages, and the operator's frame rate."""
    fmt = lambda v, f="%.1f": "–" if v is None else f % v
    L = ["Live map (the server's statistics at the end of the %s run: since it started, all profiles streamed before it included; "
         "frames read = the source's frames due, those it dropped while fusion was busy included: latest wins); "
         "%s." % ("F2", load), "",
         "| dataset | track | frames read / fused / skipped / lost | skipped | read + fusion ms | read | track | measure | index | associate | update | clean | snapshot | surfels (stable) | operator fps |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for n in live:
        runs = live[n]
        r = runs.get("F2") or next(iter(runs.values()))
        m = r.get("live_map")
        if not m:
            L.append("| %s | – | no live-map statistics reached the operator | | | | | | | | | | | | %s |" % (n, fmt(r["fps"])))
            continue
        st = m["stages_ms"]
        track = live_track(n)
        L.append("| %s | %s | %d / %d / %d / %d | %.1f %% | %s | %s | %s | %s | %s | %s | %s | %s | %s | %dk (%dk) | %s |" % (
            n, track, m["frames_read"], m["frames_fused"], m["frames_skipped"], m["frames_lost"],
            100.0 * m["frames_skipped"] / max(1, m["frames_read"]), fmt(st["read"] + st["fusion"]),
            *(fmt(st[k]) for k in ("read", "track", "measure", "index", "associate", "update", "clean", "snapshot")),
            m["surfels"] / 1e3, m["stable_surfels"] / 1e3, fmt(r["fps"])))
    return L


def git_commit():
    return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()


def live_track(name):
    """How the live pass tracks the camera of `name`: icp or the source's ground truth (gt)."""
    return "icp" if "--track" in LIVE_PASS.get(name, []) else "gt"


def live_components(live):
    """Table V: per profile, each component's mean over the live datasets."""
    return {p: {c: mean([live[n][p]["components_ms"].get(c) for n in live]) for c in COMPONENTS} for p in PROFILES}


def load_text(before, after):
    return "load average %.1f before, %.1f after (1 min; %d cores)" % (before, after, os.cpu_count() or 0)


def live_only(a, names):
    """--live-only: the live pass alone (Table V's per-component times and the live map's own
    figures), written into the Table V section of the page in place; the other sections stay."""
    names = [n for n in names if n in LIVE]
    if not names:
        sys.exit("evaluate: --live-only needs a dataset the server captures itself (%s)" % ", ".join(LIVE))
    frames, seconds = a.frames or 90, a.seconds or 12
    results = os.path.abspath(a.out)
    tmp = os.path.join(results, "tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    started = time.time()
    for name in names:  # position 0 of the full run: the map's centre, the same seed
        path = os.path.join(tmp, "%s_map.ply" % name)
        extra = ["--frames", "120"] if LIVE[name][1] == "synthetic" else []
        log("%s: fusing a map for the head position" % name)
        run([exe("remote_server"), "--config", os.path.join(ROOT, "config/server.yaml")] + LIVE[name] + extra +
            ["--export-map", path, "--log-level", "warn"], timeout=900)
        center, _ = map_stats(path, tmp)
        eye, gaze = positions(center, a.positions or 5, seed=sum(map(ord, name)))[0]
        os.makedirs(os.path.join(tmp, name, "pos0"))
        write_trace(os.path.join(tmp, name, "pos0", "gaze.csv"), eye, gaze)
    load0 = os.getloadavg()[0]
    live = live_pass(names, tmp, frames, seconds)
    load = load_text(load0, os.getloadavg()[0])
    for n in live:
        for p in PROFILES:
            derive(live[n][p])
    commit = git_commit()
    ev = {"live": live, "frames": frames, "seconds": seconds, "commit": commit, "date": time.strftime("%Y-%m-%d"),
          "load": load, "duration_s": time.time() - started}
    json.dump(ev, open(os.path.join(results, "live.json"), "w"), indent=1)
    shutil.rmtree(tmp, ignore_errors=True)
    components = live_components(live)
    section = table_v_lines(components, live, load) + ["", "Table V and the live map from `scripts/evaluate.sh --live-only` at commit `%s`, %s (%.0f min)." % (
        commit, ev["date"], ev["duration_s"] / 60)]
    page = os.path.join(ROOT, "docs", "RESULTS.md")
    if not os.path.exists(page):
        sys.exit("evaluate: --live-only rewrites the Table V section of %s, which is missing (run the full evaluation)" % page)
    replace_section(page, "## Per-component times, ms per frame (Table V)", section)
    log("live pass written to %s (Table V section) and %s" % (page, os.path.join(results, "live.json")))
    for line in section:
        print(line)


def replace_section(page, heading, lines):
    """Replaces section `heading` of the page (up to the next "## ") with `lines` (heading first)."""
    old = open(page).read().splitlines()
    start = next((i for i, l in enumerate(old) if l.startswith(heading)), None)
    if start is None:
        sys.exit("evaluate: %s has no section '%s'" % (page, heading))
    end = next((i for i in range(start + 1, len(old)) if old[i].startswith("## ")), len(old))
    open(page, "w").write("\n".join(old[:start] + lines + [""] + old[end:]) + "\n")


def table_v_lines(components, live, load=None):
    """The Table V section: per-component means over the live datasets, then the live map's figures."""
    fmt = lambda v, f="%.1f": "–" if v is None else f % v
    L = ["## Per-component times, ms per frame (Table V)", ""]
    if not components:
        return L + ["No live pass in this run (the datasets were clouds the server cannot capture itself)."]
    L += ["Live pass: the server captures, fuses and streams %s itself (loopback, gaze of position 0, sources paced at their "
          "frame rate; %s); means over %s." % (", ".join("%s (%s)" % (n, live_track(n)) for n in live),
                                                "tracking in brackets", "the frames each profile received"), "",
          "| profile | " + " | ".join(COMPONENTS) + " |", "| --- |" + " ---: |" * len(COMPONENTS)]
    for p in PROFILES:
        L.append("| %s | %s |" % (p, " | ".join(fmt(components[p][c], "%.2f") for c in COMPONENTS)))
    L += ["", "read = the source's frame (for the synthetic scenes that is rendering the simulated camera, docs/CAPTURE.md; "
              "for redkitchen decoding its PNG files); fusion = tracking + surfel fusion + the map snapshot; "
              "ray cast = the gaze ray into the map (Embree); decoding and conversion are the operator's.", ""]
    L += live_map_lines(live, load or "machine load not recorded")
    L += ["", PAPER_TABLE_V]
    return L


def report(results, ev):
    """summary.json, the CSVs, the plots and the results page from a run's evaluation.json."""
    per, live, notes, modes, conds = ev["datasets"], ev["live"], ev["notes"], ev["modes"], ev["conditions"]
    for r in [pos["stream"][c][p] for d in per.values() for pos in d["positions"] for c in pos["stream"] for p in pos["stream"][c]] + \
             [live[n][p] for n in live for p in PROFILES]:
        derive(r)
    summary = {"profiles": aggregate(per, conds[0]) if conds else {}, "condition": conds[0] if conds else None,
               "conditions": {c: {"mode": modes[c], "profiles": aggregate(per, c), "rate_control": aggregate_rate(per, c)} for c in conds},
               "components_ms": live_components(live) if live else {},
               "datasets": {n: {"map_points": per[n]["map_points"], "positions": len(per[n]["positions"])} for n in per},
               "frames_per_run": ev["frames"], "max_seconds_per_run": ev["seconds"], "duration_s": ev["duration_s"], "notes": notes}
    json.dump(summary, open(os.path.join(results, "summary.json"), "w"), indent=1)
    write_csvs(results, per, live, summary, conds)
    plots(results, summary, conds)
    page = os.path.join(results, "RESULTS.md") if ev["quick"] else os.path.join(ROOT, "docs", "RESULTS.md")
    write_results_md(page, summary, per, live, conds, modes, ev)
    if not ev["quick"] and os.path.exists(os.path.join(results, "summary.png")):
        os.makedirs(os.path.join(ROOT, "docs", "images"), exist_ok=True)
        shutil.copy(os.path.join(results, "summary.png"), os.path.join(ROOT, "docs", "images", "evaluation_summary.png"))
    log("done in %.0f s; %s" % (summary["duration_s"], page))
    print(json.dumps(summary["profiles"], indent=1))
    # The run must have measured what it promises (summary.json's fields), or it fails.
    want = ["points_per_frame", "bytes_per_frame", "bandwidth_MBps", "m2p_p50_ms", "m2p_p99_ms", "acuity_error_share"]
    bad = [(p, k) for p in PROFILES for k in want + (["psnr_vd_db", "psnr_d1_db"] if p != "FREF" else [])
           if summary["profiles"].get(p, {}).get(k) is None]
    if bad:
        sys.exit("evaluate: no measurement for %s" % ", ".join("%s.%s" % b for b in bad))
    print(verdict(summary, conds))


def verdict(summary, conds):
    """One line against the main target (docs/RESULTS.md, "Against the expected reductions"): F1-F3
    at least 60 % fewer bytes per frame than FREF under every condition run. Informational: the exit
    status says only whether everything was measured."""
    misses, checked = [], 0
    for c in conds:
        P = summary["conditions"][c]["profiles"]
        fb = P.get("FREF", {}).get("bytes_per_frame")
        for p in ("F1", "F2", "F3"):
            b = P.get(p, {}).get("bytes_per_frame")
            if not fb or b is None:
                continue
            checked += 1
            if 1 - b / fb < 0.6:
                misses.append("%s %s -%.0f %%" % (c, p, 100 * (1 - b / fb)))
    if not checked:
        return "evaluate: no verdict (FREF or F1-F3 bytes per frame missing)"
    if misses:
        return "evaluate: FAIL (F1-F3 >= 60 %% fewer bytes per frame than FREF: missed by %s)" % ", ".join(misses)
    return "evaluate: PASS (F1-F3 >= 60 %% fewer bytes per frame than FREF in all %d profile x condition pairs)" % checked


def write_csvs(results, per, live, summary, conds):
    with open(os.path.join(results, "runs.csv"), "w", newline="") as f:
        w = csv.writer(f)
        keys = STREAM_KEYS + ["frames", "client_bytes", "socket_bytes", "link_bytes", "dropped_frames", "late_chunks"]
        w.writerow(["dataset", "position", "distance_m", "condition", "profile"] + keys + ["comp_" + c for c in COMPONENTS])
        rows = [(n, k, pos["distance_m"], c, p, pos["stream"][c][p]) for n in per for k, pos in enumerate(per[n]["positions"])
                for c in pos["stream"] for p in PROFILES + RATE_ROWS if p in pos["stream"][c]]
        rows += [(n, 0, per[n]["positions"][0]["distance_m"], "live_loopback", p, live[n][p]) for n in live for p in PROFILES]
        for n, k, dist, c, p, r in rows:
            w.writerow([n, k, "%.3f" % dist, c, p] + [r.get(x) for x in keys] + [r["components_ms"].get(x) for x in COMPONENTS])
    with open(os.path.join(results, "quality.csv"), "w", newline="") as f:
        w = csv.writer(f)
        keys = ["points", "bytes", "d0_m", "psnr_vd_db", "psnr_d1_db", "acuity_error_share"]
        w.writerow(["dataset", "position", "distance_m", "profile"] + keys)
        for n in per:
            for k, pos in enumerate(per[n]["positions"]):
                for p in PROFILES:
                    w.writerow([n, k, "%.3f" % pos["distance_m"], p] + [pos["quality"][p][x] for x in keys])
    with open(os.path.join(results, "summary.csv"), "w", newline="") as f:
        w = csv.writer(f)
        keys = list(next(iter(summary["conditions"].values()))["profiles"]["F0"]) if summary["conditions"] else []
        w.writerow(["condition", "profile"] + keys)
        for c in conds:
            for p in PROFILES:
                w.writerow([c, p] + [summary["conditions"][c]["profiles"][p][k] for k in keys])


def plots(results, summary, conds):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        summary["notes"].append("python3-matplotlib missing: no plots")
        return
    panels = (("bandwidth_MBps", "bandwidth (MB/s)", "bandwidth"), ("m2p_p50_ms", "motion-to-photon p50 (ms)", "latency"),
              ("points_per_frame", "points per frame", "points"), ("psnr_vd_db", "PSNR_vd vs FREF (dB)", "psnr"),
              ("psnr_d1_db", "PSNR_D1 vs FREF (dB)", None), ("acuity_error_share", "acuity error share", None))
    colours = ["#4a90d9", "#e0a030", "#c04040"]

    quality_keys = {"psnr_vd_db", "psnr_d1_db", "acuity_error_share"}  # one-shot: the same under every condition

    def draw(ax, key, title):
        series = conds[:1] if key in quality_keys else conds
        width = 0.8 / max(1, len(series))
        for i, c in enumerate(series):
            vals = [summary["conditions"][c]["profiles"][p][key] or 0 for p in PROFILES]
            ax.bar([x + (i - (len(series) - 1) / 2) * width for x in range(len(PROFILES))], vals, width,
                   label="one-shot" if key in quality_keys else c, color=colours[i % 3])
        ax.set_xticks(range(len(PROFILES)))
        ax.set_xticklabels(PROFILES)
        ax.set_title(title)

    fig, axes = plt.subplots(2, 3, figsize=(15, 7))
    for ax, (key, title, _) in zip(axes.flat, panels):
        draw(ax, key, title)
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(results, "summary.png"), dpi=90)
    plt.close(fig)
    for key, title, name in panels:
        if name:
            fig, ax = plt.subplots(figsize=(6, 3.5))
            draw(ax, key, title)
            ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(os.path.join(results, "%s.png" % name), dpi=90)
            plt.close(fig)


def write_results_md(page, summary, per, live, conds, modes, ev):
    frames, seconds, n_pos, quick, commit = ev["frames"], ev["seconds"], ev["positions"], ev["quick"], ev.get("commit", "?")
    cpu = "?"
    try:
        cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")][0]
    except (OSError, IndexError):
        pass
    fmt = lambda v, f="%.1f": "–" if v is None else f % v
    L = ["# Evaluation results", "",
         "Produced by `scripts/evaluate.sh%s` at commit `%s` on %s (%d cores, no GPU), %s; the run took %.0f min." % (
             " --quick" if quick else "", commit, cpu, os.cpu_count() or 0, ev.get("date", "?"), summary["duration_s"] / 60),
         "Datasets: %s; %d head position%s each (%.1f–%.1f m from the scene centre); %d frames (at most %g s) per profile, position and condition." % (
             ", ".join("%s (%dk points)" % (n, per[n]["map_points"] / 1e3) for n in per), n_pos, "s" if n_pos > 1 else "",
             min(p["distance_m"] for d in per.values() for p in d["positions"]), max(p["distance_m"] for d in per.values() for p in d["positions"]), frames, seconds),
         "Conditions: " + "; ".join("**%s**: %s" % (c, modes[c]) for c in conds) + ".", ""]
    for n in summary["notes"]:
        L.append("- " + n)
    for c in conds:
        P = summary["conditions"][c]["profiles"]
        fb, fp = P["FREF"]["bytes_per_frame"] or 1, P["FREF"]["points_per_frame"] or 1
        L += ["", "## Points, bytes, bandwidth and latency — %s (Tables III–IV)" % c, "",
              "| profile | points/frame | vs FREF | bytes/frame | vs FREF | fps | complete | MB/s | m2p mean / p50 / p99 ms | capture-to-ready mean / p50 / p99 ms | sockets / counted |" +
              (" link / sockets |" if c != "loopback" else ""),
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |" + (" ---: |" if c != "loopback" else "")]
        for p in PROFILES:
            r = P[p]
            red = lambda v, ref: "–" if v is None or p == "FREF" else "−%.0f %%" % (100 * (1 - v / ref))
            L.append("| %s | %s | %s | %s | %s | %s | %s | %s | %s / %s / %s | %s / %s / %s | %s |" % (
                p, fmt(r["points_per_frame"], "%.0f"), red(r["points_per_frame"], fp), fmt(r["bytes_per_frame"], "%.0f"),
                red(r["bytes_per_frame"], fb), fmt(r["fps"]),
                "–" if r["complete_share"] is None else "%.0f %%" % (100 * r["complete_share"]), fmt(r["bandwidth_MBps"], "%.2f"), fmt(r["m2p_mean_ms"]), fmt(r["m2p_p50_ms"]),
                fmt(r["m2p_p99_ms"]), fmt(r["c2r_mean_ms"]), fmt(r["c2r_p50_ms"]), fmt(r["c2r_p99_ms"]), fmt(r["socket_to_client_bytes"], "%.4f")) +
                (" %s |" % fmt(r["link_to_socket_bytes"], "%.3f") if c != "loopback" else ""))
        R = summary["conditions"][c].get("rate_control") or {}
        if any(R.get(p) for p in RATE_PROFILES):
            L += ["", "Rate control (`stream.rate_control`, docs/RATE.md) — %s: the same runs of F2 and F3 without (off) and with it "
                  "(auto); level = the mean quality level of the frames (0 = the profile exactly), complete = the share of frames "
                  "with every region new." % c, "",
                  "| profile | rate_control | fps | complete | level | bytes/frame | MB/s | m2p p50 / p99 ms |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
            for p in RATE_PROFILES:
                for mode in ("off", "auto"):
                    r = R.get(p, {}).get(mode)
                    if not r:
                        continue
                    L.append("| %s | %s | %s | %s | %s | %s | %s | %s / %s |" % (
                        p, mode, fmt(r["fps"]), "–" if r["complete_share"] is None else "%.0f %%" % (100 * r["complete_share"]),
                        fmt(r["quality_level"], "%.2f"), fmt(r["bytes_per_frame"], "%.0f"), fmt(r["bandwidth_MBps"], "%.2f"),
                        fmt(r["m2p_p50_ms"]), fmt(r["m2p_p99_ms"])))
    L += ["", "Paper (BAL / OFF / LIV, GTX 1080, Wi-Fi): points/frame, MB/s and latency ms:", "",
          "| profile | points | MB/s | latency ms |", "| --- | --- | --- | --- |"]
    for p in PROFILES:
        L.append("| %s | %s | %s | %s |" % (p, " / ".join("%dk" % (v / 1e3) for v in PAPER["points"][p]),
                                           " / ".join("%.2f" % v for v in PAPER["MBps"][p]), " / ".join("%d" % v for v in PAPER["latency_ms"][p])))
    L += [""] + table_v_lines(summary["components_ms"], live, ev.get("load"))
    L += ["", "## Quality (Figure 10) and the acuity-weighted error", "",
          "Identical eye and gaze for every profile (one-shot mode); PSNR of each profile's decoded cloud against FREF's decoded cloud; "
          "the acuity error share against the map.", "",
          "| profile | PSNR_vd dB vs FREF | PSNR_D1 dB vs FREF | acuity error share | paper PSNR_vd dB |", "| --- | ---: | ---: | ---: | ---: |"]
    Q = summary["profiles"]
    for p in PROFILES:
        L.append("| %s | %s | %s | %s | %s |" % (p, fmt(Q[p]["psnr_vd_db"]), fmt(Q[p]["psnr_d1_db"]), fmt(Q[p]["acuity_error_share"], "%.3f"),
                                                fmt(PAPER["psnr_vd_db"].get(p))))
    L += ["", "Per dataset (mean over positions):", "", "| dataset | " + " | ".join("%s points / PSNR_D1 / acuity" % p for p in PROFILES) + " |",
          "| --- |" + " ---: |" * len(PROFILES)]
    for n in per:
        cells = []
        for p in PROFILES:
            qs = [pos["quality"][p] for pos in per[n]["positions"]]
            cells.append("%s / %s / %s" % (fmt(mean([q["points"] for q in qs]), "%.0f"), fmt(mean([q["psnr_d1_db"] for q in qs])),
                                           fmt(mean([q["acuity_error_share"] for q in qs]), "%.3f")))
        L.append("| %s | %s |" % (n, " | ".join(cells)))
    L += ["", "The acuity error share counts the map points whose nearest decoded point, seen from the eye, is farther than "
              "MAR(E) at their eccentricity E (common/acuity_error): 0 means nothing the eye could resolve was lost.", "",
          "![summary](%s)" % ("summary.png" if quick else "images/evaluation_summary.png"), ""]
    L += kept_section(page, "## Exact vs lod sampling")  # written by --sampling-compare, a separate run
    L += targets(summary, conds, per)
    L += EXPLANATION.splitlines()
    os.makedirs(os.path.dirname(page), exist_ok=True)
    open(page, "w").write("\n".join(L) + "\n")


def kept_section(page, heading):
    """The lines of section `heading` of the existing page (up to the next "## "), to carry over."""
    if not os.path.exists(page):
        return []
    lines, out = open(page).read().splitlines(), []
    for line in lines:
        if out and line.startswith("## "):
            break
        if out or line.startswith(heading):
            out.append(line)
    return out


def targets(summary, conds, per):
    """The issue's expectations, checked against this run's numbers."""
    L = ["## Against the expected reductions", ""]
    for c in conds:
        P = summary["conditions"][c]["profiles"]
        fb = P["FREF"]["bytes_per_frame"]
        if not fb:
            continue
        red = {p: 100 * (1 - P[p]["bytes_per_frame"] / fb) for p in PROFILES[:4]}
        fewest = min(PROFILES[:4], key=lambda p: P[p]["bytes_per_frame"])
        L.append("- %s: bytes per frame against FREF F0 −%.0f %%, F1 −%.0f %%, F2 −%.0f %%, F3 −%.0f %% (F1–F3 ≥ 60 %%: %s; the paper 55–61 %%); "
                 "fewest bytes: %s (F0 expected%s); m2p p50 F0–F3 %.0f–%.0f ms, FREF %.0f ms (the paper 190–257 and 562–622 ms)." % (
                     c, red["F0"], red["F1"], red["F2"], red["F3"], "yes" if min(red[p] for p in ("F1", "F2", "F3")) >= 60 else "no",
                     fewest, "" if fewest == "F0" else "; see below", min(P[p]["m2p_p50_ms"] for p in PROFILES[:4]),
                     max(P[p]["m2p_p50_ms"] for p in PROFILES[:4]), P["FREF"]["m2p_p50_ms"]))
    if per:
        by = []
        for n in per:
            pts = {p: mean([pos["quality"][p]["bytes"] for pos in per[n]["positions"]]) for p in PROFILES}
            by.append("%s %s" % (n, min(PROFILES[:4], key=lambda p: pts[p])))
        L.append("- Fewest bytes per dataset (one-shot): " + ", ".join(by) + ".")
    return L + [""]


EXPLANATION = """## Where and why our numbers differ from the paper's

- **Latency.** The paper's 190–257 ms (F0–F3) and 562–622 ms (FREF) include a GPU renderer, Unreal
  Engine and Wi-Fi; ours is motion-to-photon up to the frame being ready for the renderer (the gaze
  sample's time to the frame's release by the synchronization buffer, with the clock offset
  measured by the client), on CPUs. FREF's latency is dominated by PCL's octree coder, which runs at
  a few frames per second on one core of this machine.
- **Bandwidth.** MB/s is what each profile *used* (bytes received over the time frames flowed):
  the foveated profiles run at the server's 30 fps while FREF runs as fast as PCL's coder allows,
  so bytes per frame (what the server encoded for a frame) is the fair comparison of the payloads.
  On a link slower than a profile's 30 fps × bytes/frame, latest-wins drops the chunks that would
  queue, and the client releases frames whose slow regions reuse their previous version: fps stays
  up and latency bounded while MB/s stays under the link rate ("complete" is the share of frames
  with every region new). Our client counts every message byte and checks
  it against the kernel's TCP_INFO byte counter of its sockets (the "sockets / counted" column);
  on emulated links the operator's interface counter (bytes with their TCP/IP headers) against the
  sockets' count is shown too ("link / sockets").
- **F0 against F1–F3.** F0 is the whole map at the near-peripheral (18°) voxel size; F1–F3 put
  everything beyond 18° or 30° at the far-peripheral (60°) size, three times coarser. Which is
  smaller depends on where the map lies around the gaze. Seen from outside, with the scene in front
  of the eye (the paper's single camera views, office1, the redkitchen positions), most points lie
  within the inner cones, and F0 is the smallest profile as in the paper. With the eye inside a
  fused room (LIV, OFF, BAL), most of the map lies beyond 18°, and F0 carries more points than F1–F3.
  The per-dataset table shows both cases. The same geometry orders the acuity error share: in the
  rooms F0 stays close to what the eye resolves beyond 18° while F1's 60° remainder does not; in
  the scenes in front of the eye F0's coarse centre loses what the fovea resolves, and F0 is worst
  of all, as the paper found it. F3 loses the least everywhere (0.3–1.3 % of the points).
- **PSNR_vd.** We compute Eq. 14–16 as written: density = neighbours within R over the sphere's
  volume, R the mean voxel size of F3's sampled regions at the frame's d0, the peak from the mean
  density of each reference point's k = 10 nearest neighbours, the symmetric RMS of the density
  differences. The paper does not give its density units or normalization, and its 69.5–71.6 dB
  cannot be reproduced from the text; our absolute values are not comparable with it. D1 PSNR (peak
  = the reference's bounding-box diagonal) and the acuity error share are standard and
  reproducible, and they order the profiles.
- **Loss.** This kernel has no `tc netem`: scripts/netlink.sh emulates the links with `tbf` (rate)
  and an NFQUEUE packet delayer/dropper (delay and loss per packet, both directions; docs/NETWORK.md).
"""


if __name__ == "__main__":
    main()
