#!/usr/bin/env python3
"""Seed corpora for the fuzz harnesses: small cuts of ../shared/data/real (never committed) plus
a few synthetic files. Usage: make_seeds.py <shared data/real folder> <output folder>; writes
<output>/<harness>/ for each harness of tests/fuzz."""
import glob
import json
import os
import struct
import sys


def put(out, harness, name, data):
    os.makedirs(os.path.join(out, harness), exist_ok=True)
    with open(os.path.join(out, harness, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def head(path, n):
    with open(path, "rb") as f:
        return f.read(n)


def lzf_literals(raw):
    """LZF stream of literal runs only (control byte L: L + 1 literal bytes), which PCL decodes."""
    out = bytearray()
    for i in range(0, len(raw), 32):
        chunk = raw[i:i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def pcd_seeds(out):
    header = ("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
              "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA {}\n")
    pts = [(1.0, 2.0, 3.0, 10.0), (4.0, 5.0, 6.0, 20.0), (float("nan"), 0.0, 1.0, 5.0)]
    put(out, "pcd", "ascii.pcd",
        header.format("ascii") + "".join("%g %g %g %g\n" % p for p in pts))
    rows = b"".join(struct.pack("<4f", *p) for p in pts)
    put(out, "pcd", "binary.pcd", header.format("binary").encode() + rows)
    cols = b"".join(struct.pack("<3f", *(p[k] for p in pts)) for k in range(4))
    comp = lzf_literals(cols)
    put(out, "pcd", "binary_compressed.pcd", header.format("binary_compressed").encode() +
        struct.pack("<II", len(comp), len(cols)) + comp)


def main(real, out):
    for i, b in enumerate(sorted(glob.glob(os.path.join(real, "kitti_*", "**", "*.bin"),
                                           recursive=True))[:3]):
        put(out, "kitti_bin", "real%d.bin" % i, head(b, 1024))
    put(out, "kitti_bin", "nan.bin", struct.pack("<8f", 1, 2, 3, 0.5, float("nan"), 0, 1, 0.1))
    calibs = sorted(glob.glob(os.path.join(real, "kitti_*", "**", "calib*", "*.txt"),
                              recursive=True))[:2]
    calibs += sorted(glob.glob(os.path.join(real, "kitti_odometry_minikitti", "sequences", "05",
                                            "calib*.txt")))
    for i, c in enumerate(calibs[:4]):
        put(out, "kitti_calib", "real%d.txt" % i, head(c, 1 << 16))
    for i, p in enumerate(sorted(glob.glob(os.path.join(real, "kitti_odometry_minikitti", "**",
                                                         "poses*.txt"), recursive=True))[:2]):
        put(out, "poses", "real%d.txt" % i, head(p, 1 << 16))
    pcd_seeds(out)
    ascii_pcd = os.path.join(real, "opencalib", "manual_calib", "0.pcd")
    if os.path.exists(ascii_pcd):
        put(out, "pcd", "real_ascii.pcd", head(ascii_pcd, 2048).rsplit(b"\n", 1)[0] + b"\n")
    for i, d in enumerate(sorted(glob.glob(os.path.join(real, "opencalib", "*")))):
        intr = glob.glob(os.path.join(d, "*-intrinsic.json"))
        extr = glob.glob(os.path.join(d, "*-extrinsic.json"))
        if intr and extr:
            put(out, "opencalib_json", "real%d.json" % i,
                head(intr[0], 1 << 16) + b"\0" + head(extr[0], 1 << 16))
    frames = {"format": "camreloc_frames", "version": 1, "frames": [{
        "id": "a", "image": "image.png", "scan": "scan.bin", "scan_format": "kitti",
        "intensity_scale": 1.0, "drop_invalid_points": True,
        "camera": {"model": "pinhole", "width": 16, "height": 8, "fx": 10.0, "fy": 10.0,
                   "cx": 8.0, "cy": 4.0},
        "cam_from_lidar": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "map_from_lidar": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]]}]}
    put(out, "frames_json", "frames.json", json.dumps(frames, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
