"""Writes a synthetic RealSense recording (.bag) for the `realsense` feature's tests.

librealsense's software device stands in for a camera: one colour sensor (640x480 RGB8) and one
depth sensor (640x480 Z16, depth units 0.001 m), 6 fps, GlobalTime timestamps. The pixels encode
what the tests check: red = 20 x frame number (ordering), green = floor(0.4 x column) (the crop and area
resize), blue = row / 2; depth = 400 + column (nearest-neighbour resize, byte for byte). Frame 6 is
left out, so playback has a frame-number gap the adapter must count as a drop.

Usage: python make-realsense-bag.py OUT.bag
"""

import sys

import pyrealsense2 as rs

# 6 fps (a D435 mode): playback is real time, and at 30 fps a busy machine made librealsense drop
# frames before the adapter saw them, so the test could not tell its own drops from the player's.
W, H, FPS = 640, 480, 6
FRAMES = [n for n in range(12) if n != 6]


def intrinsics():
    i = rs.intrinsics()
    i.width, i.height = W, H
    i.fx, i.fy, i.ppx, i.ppy = 600.0, 600.0, 320.0, 240.0
    i.model = rs.distortion.brown_conrady
    i.coeffs = [0.0] * 5
    return i


def stream(kind, uid, fmt, bpp):
    s = rs.video_stream()
    s.type, s.index, s.uid = kind, 0, uid
    s.width, s.height, s.fps, s.bpp, s.fmt = W, H, FPS, bpp, fmt
    s.intrinsics = intrinsics()
    return s


def frame(profile, pixels, stride, bpp, n):
    f = rs.software_video_frame()
    f.pixels, f.stride, f.bpp = pixels, stride, bpp
    f.timestamp = 1000.0 + n * 1000.0 / FPS
    f.domain = rs.timestamp_domain.global_time
    f.frame_number = n
    f.profile = profile.as_video_stream_profile()
    return f


def main(out):
    dev = rs.software_device()
    colour = dev.add_sensor("Color")
    depth = dev.add_sensor("Depth")
    cp = colour.add_video_stream(stream(rs.stream.color, 0, rs.format.rgb8, 3))
    dp = depth.add_video_stream(stream(rs.stream.depth, 1, rs.format.z16, 2))
    depth.add_read_only_option(rs.option.depth_units, 0.001)
    recorder = rs.recorder(out, dev)
    queue = rs.frame_queue(16)
    colour.open(cp)
    depth.open(dp)
    colour.start(queue)
    depth.start(queue)
    green = bytes(int(0.4 * x) for x in range(W))
    depth_row = b"".join((400 + x).to_bytes(2, "little") for x in range(W))
    for n in FRAMES:
        rows = []
        for y in range(H):
            row = bytearray(W * 3)
            row[0::3] = bytes([(20 * n) & 255]) * W
            row[1::3] = green
            row[2::3] = bytes([y // 2]) * W
            rows.append(bytes(row))
        colour.on_video_frame(frame(cp, b"".join(rows), W * 3, 3, n))
        depth.on_video_frame(frame(dp, depth_row * H, W * 2, 2, n))
    colour.stop()
    depth.stop()
    colour.close()
    depth.close()
    del recorder  # closing the recorder finishes the file


if __name__ == "__main__":
    main(sys.argv[1])
