#!/usr/bin/env python3
"""Reads the Fovea rendering handoff from Python (ctypes mirror of fovea_handoff.h, numpy), the
way a tool outside C++ would, and checks it against the client's own PLY dumps.

  handoff_check.py read NAME OUTDIR [--frames N] [--timeout-s T]
      reads N whole frames (seqlock: sequence even and unchanged across the copy), checks each
      texel against the slot's region table and that every texel past the points is empty, saves
      the frames as OUTDIR/py_frame_<id>.npz and a summary OUTDIR/py_read.json
  handoff_check.py verify WORKDIR
      compares the saved frames with WORKDIR/dump/frame_<id>.ply (map frame O, metres): positions
      must be Eq. 3 of those points in Unreal's frame (cm), colours and regions equal; checks the
      example reader's JSON lines (WORKDIR/reader*.jsonl).
Exit status 0 when everything holds, 1 otherwise (with a message).
"""
import ctypes
import glob
import json
import mmap
import os
import sys
import time

import numpy as np

MAGIC, VERSION, SLOTS, MAX_REGIONS, JOINTS, ROBOT_POINTS = 0x44484F46, 1, 3, 8, 7, 10
WRITER_CLOSED = 2


class Header(ctypes.Structure):
    _fields_ = [("magic", ctypes.c_uint32), ("version", ctypes.c_uint32), ("header_bytes", ctypes.c_uint32),
                ("slot_count", ctypes.c_uint32), ("texture_width", ctypes.c_uint32), ("texture_height", ctypes.c_uint32),
                ("max_regions", ctypes.c_uint32), ("reserved0", ctypes.c_uint32), ("slot_bytes", ctypes.c_uint64),
                ("slot_header_bytes", ctypes.c_uint64), ("positions_offset", ctypes.c_uint64),
                ("positions_bytes", ctypes.c_uint64), ("colors_offset", ctypes.c_uint64), ("colors_bytes", ctypes.c_uint64),
                ("total_bytes", ctypes.c_uint64), ("writer_pid", ctypes.c_int64), ("created_time_ns", ctypes.c_int64),
                ("latest", ctypes.c_uint64), ("writer_state", ctypes.c_uint64), ("heartbeat_ns", ctypes.c_uint64)]


class Slot(ctypes.Structure):
    _fields_ = [("sequence", ctypes.c_uint64), ("publication", ctypes.c_uint64), ("frame_id", ctypes.c_uint64),
                ("capture_time_ns", ctypes.c_int64), ("ready_time_ns", ctypes.c_int64), ("written_time_ns", ctypes.c_int64),
                ("point_count", ctypes.c_uint32), ("region_count", ctypes.c_uint32), ("used_height", ctypes.c_uint32),
                ("dropped_points", ctypes.c_uint32), ("region_point_count", ctypes.c_uint32 * MAX_REGIONS),
                ("region_first_texel", ctypes.c_uint32 * MAX_REGIONS),
                ("region_splat_size_cm", ctypes.c_float * MAX_REGIONS),
                ("region_voxel_size_m", ctypes.c_float * MAX_REGIONS), ("profile", ctypes.c_char * 16),
                ("complete", ctypes.c_uint32), ("camera_valid", ctypes.c_uint32),
                ("camera_position_U_cm", ctypes.c_double * 3), ("camera_orientation_U_xyzw", ctypes.c_double * 4),
                ("gaze_direction_U", ctypes.c_double * 3), ("robot_valid", ctypes.c_uint32),
                ("robot_flags", ctypes.c_uint32), ("robot_q_rad", ctypes.c_double * JOINTS),
                ("robot_gripper_width_m", ctypes.c_double), ("robot_server_timestamp_ns", ctypes.c_int64),
                ("robot_points_U_cm", (ctypes.c_double * 3) * ROBOT_POINTS)]


def fail(msg):
    print("handoff_check: FAIL: " + msg, file=sys.stderr)
    sys.exit(1)


def u64(mm, offset):
    return int(np.frombuffer(mm, dtype="<u8", count=1, offset=offset)[0])  # one aligned 8-byte load


def read(name, outdir, frames_wanted, timeout_s):
    path = "/dev/shm/" + name
    t0 = time.time()
    while not os.path.exists(path):
        if time.time() - t0 > timeout_s:
            fail(path + " never appeared")
        time.sleep(0.02)
    while True:  # the writer stores the magic last, after sizing the segment and filling the header
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            mm = mmap.mmap(f.fileno(), 0, prot=mmap.PROT_READ) if size >= ctypes.sizeof(Header) else None
        if mm is not None and int(np.frombuffer(mm, dtype="<u4", count=1)[0]) != 0:
            break
        if time.time() - t0 > timeout_s:
            fail(path + " never got its header")
        time.sleep(0.01)
    hdr = Header.from_buffer_copy(mm[:ctypes.sizeof(Header)])
    if hdr.magic != MAGIC or hdr.version != VERSION or hdr.slot_count != SLOTS:
        fail("bad magic/version/slots: %x %d %d" % (hdr.magic, hdr.version, hdr.slot_count))
    if hdr.slot_header_bytes < ctypes.sizeof(Slot) or hdr.positions_bytes != hdr.texture_width * hdr.texture_height * 16:
        fail("layout does not match fovea_handoff.h (slot %d bytes, header says %d)" % (ctypes.sizeof(Slot), hdr.slot_header_bytes))
    if len(mm) < hdr.total_bytes:
        fail("segment smaller than total_bytes")
    capacity = hdr.texture_width * hdr.texture_height
    latest_off = Header.latest.offset
    state_off = Header.writer_state.offset
    got, last_pub, retries, saved = [], 0, 0, 0
    t_last = time.time()
    while len(got) < frames_wanted:
        latest = u64(mm, latest_off)
        if latest >> 8 == last_pub:
            if u64(mm, state_off) == WRITER_CLOSED or time.time() - t_last > timeout_s:
                break
            time.sleep(0.001)
            continue
        slot = latest & 0xFF
        base = hdr.header_bytes + slot * hdr.slot_bytes
        s1 = u64(mm, base)
        if s1 & 1:
            retries += 1
            continue
        info = Slot.from_buffer_copy(mm[base:base + ctypes.sizeof(Slot)])
        pos_off, col_off = base + hdr.positions_offset, base + hdr.colors_offset
        pos = np.frombuffer(mm[pos_off:pos_off + capacity * 16], dtype="<f4").reshape(-1, 4).copy()
        col = np.frombuffer(mm[col_off:col_off + capacity * 4], dtype="u1").reshape(-1, 4).copy()
        if u64(mm, base) != s1:
            retries += 1
            continue  # torn: the writer came round to this slot during the copy
        last_pub = info.publication
        t_last = time.time()
        n = info.point_count
        # The slot's own promises, texel by texel.
        if n > capacity or info.region_count > MAX_REGIONS:
            fail("frame %d: impossible counts" % info.frame_id)
        at = 0
        for k in range(info.region_count):
            a, c = info.region_first_texel[k], info.region_point_count[k]
            if a != at:
                fail("frame %d: region %d starts at %d, expected %d" % (info.frame_id, k, a, at))
            if c and (np.any(col[a:a + c, 3] != k) or np.any(pos[a:a + c, 3] != np.float32(info.region_splat_size_cm[k]))):
                fail("frame %d: region %d texels disagree with the region table (torn frame accepted?)" % (info.frame_id, k))
            at += c
        if at != n:
            fail("frame %d: regions hold %d texels, point_count %d" % (info.frame_id, at, n))
        if np.any(pos[n:] != 0):
            fail("frame %d: texels past point_count are not empty" % info.frame_id)
        if info.used_height != (n + hdr.texture_width - 1) // hdr.texture_width:
            fail("frame %d: used_height %d" % (info.frame_id, info.used_height))
        rec = {"frame_id": info.frame_id, "publication": info.publication, "points": n,
               "regions": [info.region_point_count[k] for k in range(info.region_count)],
               "profile": info.profile.decode(), "camera_valid": info.camera_valid, "robot_valid": info.robot_valid}
        got.append(rec)
        if saved < 5:
            np.savez(os.path.join(outdir, "py_frame_%d.npz" % info.frame_id), pos=pos[:n], col=col[:n],
                     regions=np.array(rec["regions"]), camera=np.array(info.camera_position_U_cm),
                     gaze=np.array(info.gaze_direction_U), camera_valid=info.camera_valid, robot_valid=info.robot_valid,
                     robot_points=np.array([list(p) for p in info.robot_points_U_cm]),
                     splat=np.array([info.region_splat_size_cm[k] for k in range(info.region_count)]),
                     voxel=np.array([info.region_voxel_size_m[k] for k in range(info.region_count)]))
            saved += 1
    json.dump({"frames": got, "retries": retries, "texture_width": hdr.texture_width,
               "texture_height": hdr.texture_height}, open(os.path.join(outdir, "py_read.json"), "w"))
    print("handoff_check: read %d whole frames (%d torn reads retried)" % (len(got), retries))
    if len(got) < frames_wanted:
        fail("only %d of %d frames" % (len(got), frames_wanted))


def load_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    if "property uchar region" not in header or "binary_little_endian" not in header:
        fail(path + ": not the client's PLY layout")
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1"), ("region", "u1")])
    return np.frombuffer(data[end:], dtype=dt)


def verify(work):
    # Eq. 3 as frames.hpp states it: x_U = -z_O, y_U = x_O, z_U = y_O, times 100 (m -> cm).
    B = np.array([[0, 0, -1], [1, 0, 0], [0, 1, 0]], dtype=np.float64) * 100.0
    saved = sorted(glob.glob(os.path.join(work, "py_frame_*.npz")))
    if not saved:
        fail("no frames saved by the Python reader")
    compared = 0
    for f in saved:
        fid = int(os.path.basename(f)[len("py_frame_"):-4])
        ply = os.path.join(work, "dump", "frame_%d.ply" % fid)
        if not os.path.exists(ply):
            continue  # dumped frames are the released ones; the handoff holds the same ids
        z = np.load(f)
        v = load_ply(ply)
        pos, col = z["pos"], z["col"]
        if len(v) != len(pos):
            fail("frame %d: %d points in the handoff, %d in the PLY dump" % (fid, len(pos), len(v)))
        p_O = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
        p_U = p_O @ B.T
        err = np.max(np.abs(pos[:, :3] - p_U)) if len(v) else 0.0
        if not err < 1e-3 * (1 + np.max(np.abs(p_U))):
            fail("frame %d: handoff positions differ from Eq. 3 of the dumped points by %.4g cm" % (fid, err))
        if np.any(col[:, 0] != v["r"]) or np.any(col[:, 1] != v["g"]) or np.any(col[:, 2] != v["b"]):
            fail("frame %d: colours differ" % fid)
        if np.any(col[:, 3] != v["region"]):
            fail("frame %d: region indices differ" % fid)
        counts = np.bincount(v["region"], minlength=len(z["regions"]))
        if list(counts) != list(z["regions"]):
            fail("frame %d: region counts %s vs PLY %s" % (fid, list(z["regions"]), list(counts)))
        # Splat sizes: the region's voxel edge in cm, at least the configured minimum (0.5 cm).
        if not np.allclose(z["splat"], np.maximum(z["voxel"] * 100.0, 0.5), rtol=1e-5):
            fail("frame %d: splat sizes %s for voxels %s" % (fid, z["splat"], z["voxel"]))
        # The camera is the viewer's default (eye at the map origin, looking along +z_O) and the
        # gaze the centre ray: in U that is the origin and -x.
        if not z["camera_valid"] or np.max(np.abs(z["camera"])) > 1e-9 or np.max(np.abs(z["gaze"] - [-1, 0, 0])) > 1e-9:
            fail("frame %d: camera %s gaze %s" % (fid, z["camera"], z["gaze"]))
        if not z["robot_valid"] or np.max(np.abs(z["robot_points"][0])) > 1e-9:
            fail("frame %d: robot missing or its base is not at the map origin" % fid)
        compared += 1
        print("handoff_check: frame %d: %d points match the PLY dump (max |error| %.2g cm), regions %s"
              % (fid, len(v), err, list(counts)))
    if compared == 0:
        fail("none of the saved frames has a PLY dump")
    # The example reader: every frame whole and consistent, counts adding up, frames in order.
    for name in sorted(glob.glob(os.path.join(work, "reader*.jsonl"))):
        lines = [json.loads(l) for l in open(name) if l.strip()]
        if not lines:
            fail(name + ": no frames")
        last = 0
        for j in lines:
            if not j["consistent"] or sum(j["regions"]) != j["points"] or j["profile"] != "F2" or len(j["regions"]) != 5:
                fail(name + ": bad line " + json.dumps(j))
            if j["publication"] <= last:
                fail(name + ": publications not increasing")
            last = j["publication"]
            ply = os.path.join(work, "dump", "frame_%d.ply" % j["frame_id"])
            if os.path.exists(ply):
                counts = list(np.bincount(load_ply(ply)["region"], minlength=5))
                if counts != j["regions"]:
                    fail(name + ": frame %d counts %s vs PLY %s" % (j["frame_id"], j["regions"], counts))
        print("handoff_check: %s: %d frames, all whole and consistent, %d torn-read retries"
              % (os.path.basename(name), len(lines), sum(j["retries"] for j in lines)))
    print("handoff_check: OK (%d frames compared with the PLY dumps)" % compared)


if __name__ == "__main__":
    a = sys.argv[1:]
    if len(a) >= 3 and a[0] == "read":
        opts = dict(zip(a[3::2], a[4::2]))
        read(a[1], a[2], int(opts.get("--frames", 10)), float(opts.get("--timeout-s", 20)))
    elif len(a) == 2 and a[0] == "verify":
        verify(a[1])
    else:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
