#!/usr/bin/env python3
"""Measures an emulated link (scripts/netlink.sh) with plain TCP: round-trip time and throughput.

    link_probe.py serve HOST PORT [--lifetime S]   echo server (first byte 'e') / sink (first byte 's')
    link_probe.py rtt HOST PORT [--count N]        median/min/max RTT of N one-byte ping-pongs, ms
    link_probe.py throughput HOST PORT [--seconds S]  sends for S seconds, prints goodput in Mbit/s

The client commands print one JSON line on stdout. `serve` prints `ready` once listening and
stops by itself after --lifetime seconds (default 120).
"""
import argparse
import json
import socket
import statistics
import sys
import threading
import time


def serve(host, port, lifetime):
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((host, port))
    srv.listen(8)
    srv.settimeout(0.5)
    print("ready", flush=True)

    def handle(conn):
        with conn:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            kind = conn.recv(1)
            if kind == b"e":  # echo each byte back
                while data := conn.recv(65536):
                    conn.sendall(data)
            elif kind == b"s":  # sink: count, then report the total back when the sender shuts down
                total = 0
                while data := conn.recv(1 << 20):
                    total += len(data)
                conn.sendall(str(total).encode())

    end = time.monotonic() + lifetime
    while time.monotonic() < end:
        try:
            conn, _ = srv.accept()
        except socket.timeout:
            continue
        threading.Thread(target=handle, args=(conn,), daemon=True).start()


def connect(host, port, kind):
    s = socket.create_connection((host, port), timeout=30)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    s.sendall(kind)
    return s


def rtt(host, port, count):
    s = connect(host, port, b"e")
    samples = []
    for i in range(count + 1):
        t0 = time.monotonic()
        s.sendall(b"x")
        if s.recv(1) != b"x":
            sys.exit("rtt: connection closed")
        if i > 0:  # the first exchange also pays for the handshake's slow path
            samples.append((time.monotonic() - t0) * 1e3)
    s.close()
    return {"rtt_ms_median": round(statistics.median(samples), 2), "rtt_ms_min": round(min(samples), 2),
            "rtt_ms_max": round(max(samples), 2), "count": count}


def throughput(host, port, seconds):
    s = connect(host, port, b"s")
    chunk = b"\0" * (1 << 16)
    sent = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        s.sendall(chunk)
        sent += len(chunk)
    s.shutdown(socket.SHUT_WR)
    received = int(s.recv(64) or b"0")  # arrives once the receiver has read everything
    elapsed = time.monotonic() - t0
    s.close()
    return {"mbit_s": round(received * 8 / elapsed / 1e6, 2), "bytes": received, "seconds": round(elapsed, 2)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", choices=["serve", "rtt", "throughput"])
    ap.add_argument("host")
    ap.add_argument("port", type=int)
    ap.add_argument("--lifetime", type=float, default=120)
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=5)
    a = ap.parse_args()
    if a.cmd == "serve":
        serve(a.host, a.port, a.lifetime)
    elif a.cmd == "rtt":
        print(json.dumps(rtt(a.host, a.port, a.count)))
    else:
        print(json.dumps(throughput(a.host, a.port, a.seconds)))


if __name__ == "__main__":
    main()
