#!/usr/bin/env python3
"""Writes the malformed-input corpus (tests/corpus/<group>/...) and its manifest expected.toml.

Run from anywhere: python3 tests/corpus/generate.py   (needs numpy and scipy, for .mat files)

Every case is one file (or one folder ending in `.d`, a dataset folder) and one entry: the
reader it goes to, what must happen (`error` naming the file and saying each of `says`,
`warning` saying each of `says`, or `accepted` with no warning) and why. The test is
tests/tests/corpus.rs; README's "Malformed-input corpus" table shows the counts per reader.
Cases are written from the good file of each format by one change, so a case tests one thing.
"""
import io
import os
import shutil
import struct
import zlib

import sys

import numpy as np
from scipy.io import savemat

ROOT = os.path.dirname(os.path.abspath(__file__))
FIXTURES = os.path.join(ROOT, "..", "..", "crates", "datasets", "tests", "fixtures", "mat")
sys.path.insert(0, os.path.dirname(FIXTURES))
from make_mat_fixtures import struct_array  # noqa: E402  (the MAT fixtures' own struct writer)
CASES = []
# Rewritten from scratch each time: the case folders (this script's own output) go first.
for _name in os.listdir(ROOT):
    if os.path.isdir(os.path.join(ROOT, _name)) and _name != "__pycache__":
        shutil.rmtree(os.path.join(ROOT, _name))


def toml_str(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def split(rest):
    """`(why,)` or `(says, why)`."""
    return ((), rest[0]) if len(rest) == 1 else (rest[0], rest[1])


def case(path, data, reader, expect, *rest):
    """One file case. `data` is bytes or str; `rest` is `why` or `says, why`."""
    says, why = split(rest)
    full = os.path.join(ROOT, path)
    os.makedirs(os.path.dirname(full), exist_ok=True)
    with open(full, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    CASES.append((path, reader, expect, list(says), why))


def folder_case(path, files, reader, expect, *rest):
    """One dataset-folder case: `files` maps relative names to bytes or str (None: a folder)."""
    says, why = split(rest)
    full = os.path.join(ROOT, path)
    for name, data in files.items():
        p = os.path.join(full, name)
        if data is None:
            os.makedirs(p, exist_ok=True)
            continue
        os.makedirs(os.path.dirname(p), exist_ok=True)
        with open(p, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
    CASES.append((path, reader, expect, list(says), why))


def variants(group, stem, ext, good, reader, cases):
    """The good file (accepted) and each `(name, from, to, expect, says, why)` variant of it."""
    case(f"{group}/{stem}_good.{ext}", good, reader, "accepted", "the good file every variant starts from")
    for name, frm, to, expect, says, why in cases:
        assert frm in good, (group, name, frm)
        case(f"{group}/{stem}_{name}.{ext}", good.replace(frm, to, 1), reader, expect, says, why)


# ------------------------------------------------------------------ PNG writer (no PIL needed)
def png(width, height, pixels, bit_depth=8, color_type=2):
    """A PNG of raw rows: `pixels` is bytes of width*height*channels*(bit_depth/8)."""
    channels = {0: 1, 2: 3}[color_type]
    row = width * channels * bit_depth // 8
    raw = b"".join(b"\x00" + pixels[y * row:(y + 1) * row] for y in range(height))

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def rgb_png(w=8, h=6):
    return png(w, h, bytes((x * 30 + y * 7) % 256 for y in range(h) for x in range(w) for _ in range(3)))


def depth_png(w=8, h=6, mm=1500):
    return png(w, h, b"".join(struct.pack(">H", mm + x + y) for y in range(h) for x in range(w)), 16, 0)


def jpeg(w=16, h=16):
    from PIL import Image  # only for the JPEG cases
    buf = io.BytesIO()
    Image.new("RGB", (w, h), (120, 40, 200)).save(buf, "JPEG", quality=90)
    return buf.getvalue()


# ------------------------------------------------------------------ COLMAP text
CAMERAS_TXT = "# Camera list\n1 PINHOLE 640 480 500 510 320 240\n2 SIMPLE_PINHOLE 320 240 250 160 120\n"
variants("colmap_text", "cameras", "txt", CAMERAS_TXT, "colmap_cameras_txt", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends (Windows export) read as LF"),
    ("unknown_model", "PINHOLE", "FISHEYE_MAGIC", "error", ["FISHEYE_MAGIC"], "a camera model COLMAP does not have"),
    ("few_params", "500 510 320 240", "500 510 320", "error", ["line 2"], "PINHOLE with 3 of its 4 parameters"),
    ("extra_params", "250 160 120", "250 160 120 7", "error", ["line 3"], "SIMPLE_PINHOLE with 4 parameters"),
    ("width_text", "640 480", "six 480", "error", ["line 2"], "a width that is not a number"),
    ("width_zero", "640 480", "0 480", "error", ["line 2"], "a zero width"),
    ("width_huge", "640 480", "99999999999999999999 480", "error", ["line 2"], "a width past u64"),
    ("fx_zero", "500 510", "0 510", "error", ["fx = 0"], "a zero focal length"),
    ("fy_negative", "500 510", "500 -510", "error", ["fy = -510"], "a negative focal length"),
    ("fx_nan", "500 510", "NaN 510", "error", ["fx = NaN"], "a NaN focal length"),
    ("cx_inf", "320 240", "inf 240", "error", ["cx = inf"], "an infinite principal point"),
    ("duplicate_id", "2 SIMPLE_PINHOLE", "1 SIMPLE_PINHOLE", "error", ["camera"], "two cameras with id 1"),
    ("id_text", "1 PINHOLE", "one PINHOLE", "error", ["line 2"], "a camera id that is not an integer"),
    ("binary_garbage", "# Camera list\n", "\x00\x01\x02\xff\xfe\n", "error", [], "binary bytes in a text model"),
])
case("colmap_text/cameras_empty.txt", "", "colmap_cameras_txt", "accepted",
     "an empty camera list reads as no cameras (the model then refuses images without a camera)")

IMAGES_TXT = ("# Image list\n3 1 0 0 0 0.5 0 0 1 rgb_1.png\n10.5 20.5 7 11 12 -1\n"
              "4 0.7071068 0 0.7071068 0 1.0 0.0 2.0 1 rgb_2.png\n\n")
variants("colmap_text", "images", "txt", IMAGES_TXT, "colmap_images_txt", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends"),
    ("tx_nan", "0.5 0 0 1", "NaN 0 0 1", "error", ["line 2", "tx = NaN"], "a NaN translation"),
    ("ty_inf", "0.5 0 0 1", "0.5 inf 0 1", "error", ["line 2", "ty = inf"], "an infinite translation"),
    ("tz_1e300", "1.0 0.0 2.0", "1.0 0.0 1e300", "error", ["tz = 1e300"], "a translation of 1e300 m"),
    ("quat_zero", "3 1 0 0 0", "3 0 0 0 0", "error", ["line 2", "norm 0"], "a zero quaternion"),
    ("quat_norm2", "3 1 0 0 0", "3 2 0 0 0", "error", ["line 2", "norm 2"], "a quaternion of norm 2"),
    ("quat_nan", "3 1 0 0 0", "3 NaN 0 0 0", "error", ["line 2", "not finite"], "a NaN quaternion"),
    ("duplicate_id", "4 0.7071068", "3 0.7071068", "error", ["image id 3 is listed twice"], "two images with id 3"),
    ("few_fields", "3 1 0 0 0 0.5 0 0 1 rgb_1.png", "3 1 0 0 0 0.5 0 0", "error", ["line 2"],
     "an image line without camera id and name"),
    ("points2d_text", "10.5 20.5 7", "10.5 twenty 7", "error", ["line 3"], "a 2D point that is not a number"),
    ("points2d_nan", "10.5 20.5 7", "NaN 20.5 7", "error", ["line 3", "2D point 0", "not a finite pixel position"],
     "a NaN keypoint (found by the fuzz target: it was read into the model)"),
    ("points2d_inf", "11 12 -1", "11 inf -1", "error", ["line 3", "2D point 1"], "an infinite keypoint"),
    ("points2d_odd", "10.5 20.5 7 11 12 -1", "10.5 20.5 7 11 12", "error", ["line 3"],
     "a points2D line whose length is not a multiple of 3"),
    ("id_huge", "3 1 0 0 0 0.5", "99999999999999999999999 1 0 0 0 0.5", "error", ["line 2"], "an image id past i64"),
])

POINTS_TXT = "# 3D points\n7 1 2 3 10 20 30 0.5 3 0\n8 -1 0.5 2 255 255 255 0.25 3 1 4 0\n"
variants("colmap_text", "points3D", "txt", POINTS_TXT, "colmap_points_txt", [
    ("x_nan", "7 1 2 3", "7 NaN 2 3", "error", ["line 2", "point 7", "finite"], "a NaN point"),
    ("z_inf", "7 1 2 3", "7 1 2 inf", "error", ["line 2", "point 7", "finite"], "an infinite point"),
    ("x_1e300", "7 1 2 3", "7 1e300 2 3", "error", ["line 2", "1e300"], "a point 1e300 away"),
    ("duplicate_id", "8 -1 0.5", "7 -1 0.5", "error", ["line 3", "point id 7 is listed twice"], "two points with id 7"),
    ("error_text", "0.5 3 0", "bad 3 0", "error", ["line 2", "ERROR"], "a reprojection error in words"),
    ("color_300", "10 20 30", "300 20 30", "error", ["line 2"], "a colour channel over 255"),
    ("few_fields", "7 1 2 3 10 20 30 0.5 3 0", "7 1 2 3 10", "error", ["line 2"], "a point without colour and error"),
    ("track_odd", "3 1 4 0", "3 1 4", "error", ["line 3", "pairs"], "a track with an image id but no 2D index"),
    ("xyz_text", "7 1 2 3", "7 one 2 3", "error", ["line 2"], "a coordinate that is not a number"),
])
case("colmap_text/points3D_empty.txt", "# 3D point list with one line of data per point:\n", "colmap_points_txt",
     "accepted", "a model without sparse points (header comment only) is valid")


# ------------------------------------------------------------------ COLMAP binary
def le(fmt, *v):
    return struct.pack("<" + fmt, *v)


def cameras_bin(n=1, cam_id=1, model=1, w=640, h=480, params=(500.0, 510.0, 320.0, 240.0)):
    return le("Q", n) + le("iiQQ", cam_id, model, w, h) + b"".join(le("d", p) for p in params)


def image_rec(img_id=3, q=(1.0, 0, 0, 0), t=(0.5, 0, 0), cam=1, name=b"rgb_1.png\0", n2d=2, pts=None):
    r = le("i", img_id) + b"".join(le("d", x) for x in (*q, *t)) + le("i", cam) + name + le("Q", n2d)
    for _ in range(n2d if pts is None else pts):
        r += le("ddq", 10.5, 20.5, 7)
    return r


def images_bin(*recs, n=None):
    return le("Q", len(recs) if n is None else n) + b"".join(recs)


def points_bin(n=1, track=2, xyz=(1.0, 2.0, 3.0), entries=None):
    r = le("QQ", n, 7) + b"".join(le("d", x) for x in xyz) + bytes([10, 20, 30]) + le("d", 0.5) + le("Q", track)
    for _ in range(track if entries is None else entries):
        r += le("ii", 3, 0)
    return r


g = "colmap_bin"
case(f"{g}/cameras_good.bin", cameras_bin(), "colmap_cameras_bin", "accepted", "one PINHOLE camera")
case(f"{g}/cameras_empty.bin", b"", "colmap_cameras_bin", "error", ["truncated"], "0 bytes: no camera count")
case(f"{g}/cameras_count_huge.bin", cameras_bin(n=2**62), "colmap_cameras_bin", "error", [],
     "a count of 2^62 cameras in a 56-byte file (no allocation by the claimed count)")
case(f"{g}/cameras_cut.bin", cameras_bin()[:-5], "colmap_cameras_bin", "error", ["truncated"],
     "cut in the middle of the last parameter")
case(f"{g}/cameras_model_99.bin", cameras_bin(model=99), "colmap_cameras_bin", "error", ["99"],
     "a model id COLMAP does not have")
case(f"{g}/cameras_fx_nan.bin", cameras_bin(params=(float("nan"), 510.0, 320.0, 240.0)), "colmap_cameras_bin",
     "error", ["fx = NaN"], "a NaN focal length")
case(f"{g}/cameras_fx_zero.bin", cameras_bin(params=(0.0, 510.0, 320.0, 240.0)), "colmap_cameras_bin",
     "error", ["fx = 0"], "a zero focal length")
case(f"{g}/cameras_width_zero.bin", cameras_bin(w=0), "colmap_cameras_bin", "error", [], "a zero width")
case(f"{g}/cameras_trailing.bin", cameras_bin() + b"\x00" * 3, "colmap_cameras_bin", "error", [],
     "3 bytes after the last camera")
case(f"{g}/images_good.bin", images_bin(image_rec()), "colmap_images_bin", "accepted", "one image, two 2D points")
case(f"{g}/images_empty.bin", b"", "colmap_images_bin", "error", ["truncated"], "0 bytes")
case(f"{g}/images_count_huge.bin", images_bin(image_rec(), n=2**63 - 1), "colmap_images_bin", "error", [],
     "a count of 2^63-1 images")
case(f"{g}/images_points2d_huge.bin", images_bin(image_rec(n2d=2**61, pts=1)), "colmap_images_bin", "error", [],
     "an image claiming 2^61 2D points, holding one")
case(f"{g}/images_name_unterminated.bin", images_bin(image_rec(name=b"rgb_1.png", n2d=0))[:-8], "colmap_images_bin",
     "error", [], "an image name without its NUL terminator at the end of the file")
case(f"{g}/images_quat_zero.bin", images_bin(image_rec(q=(0.0, 0, 0, 0))), "colmap_images_bin", "error",
     ["norm 0"], "a zero quaternion")
case(f"{g}/images_t_nan.bin", images_bin(image_rec(t=(float("nan"), 0, 0))), "colmap_images_bin", "error",
     ["tx = NaN"], "a NaN translation")
case(f"{g}/images_t_inf.bin", images_bin(image_rec(t=(0, float("inf"), 0))), "colmap_images_bin", "error",
     ["ty = inf"], "an infinite translation")
case(f"{g}/images_duplicate_id.bin", images_bin(image_rec(), image_rec(name=b"rgb_2.png\0")), "colmap_images_bin",
     "error", ["twice"], "two images with id 3")
case(f"{g}/images_points2d_nan.bin", images_bin(image_rec())[:-48] + le("ddq", float("nan"), 20.5, 7) + le("ddq", 1.0, 2.0, 7),
     "colmap_images_bin", "error", ["2D point 0", "not a finite pixel position"], "a NaN keypoint")
case(f"{g}/images_cut.bin", images_bin(image_rec())[:-10], "colmap_images_bin", "error", ["only 38 bytes follow"],
     "cut in the last 2D point")
case(f"{g}/points3D_good.bin", points_bin(), "colmap_points_bin", "accepted", "one point with a track of 2")
case(f"{g}/points3D_empty_model.bin", le("Q", 0), "colmap_points_bin", "accepted", "a count of 0 points")
case(f"{g}/points3D_count_huge.bin", points_bin(n=2**60), "colmap_points_bin", "error", [], "a count of 2^60 points")
case(f"{g}/points3D_track_huge.bin", points_bin(track=2**62, entries=2), "colmap_points_bin", "error", [],
     "a track of 2^62 entries, holding 2")
case(f"{g}/points3D_nan.bin", points_bin(xyz=(float("nan"), 0, 0)), "colmap_points_bin", "error", ["point 7", "finite"],
     "a NaN point")
case(f"{g}/points3D_cut.bin", points_bin()[:-3], "colmap_points_bin", "error", ["only 13 bytes follow"], "cut in the track")
case(f"{g}/points3D_duplicate_id.bin", points_bin(n=2) + points_bin()[8:], "colmap_points_bin", "error",
     ["point id 7 is listed twice"], "two points with id 7")

# Whole models (a folder each): what only the model as a whole can say.
model_cams = "1 PINHOLE 640 480 500 510 320 240\n"
model_imgs = "1 1 0 0 0 0 0 0 1 rgb_1.png\n\n2 1 0 0 0 1 0 0 1 rgb_2.png\n\n"
folder_case("colmap_model/good.d", {"cameras.txt": model_cams, "images.txt": model_imgs, "points3D.txt": ""},
            "colmap_model", "accepted", "a text model of two images")
folder_case("colmap_model/duplicate_names.d",
            {"cameras.txt": model_cams, "images.txt": model_imgs.replace("rgb_2", "rgb_1"), "points3D.txt": ""},
            "colmap_model", "error", ["images.txt", "same name"], "two images named rgb_1.png (one pose lost)")
folder_case("colmap_model/unknown_camera.d",
            {"cameras.txt": model_cams, "images.txt": model_imgs.replace("0 1 rgb_2", "0 5 rgb_2"),
             "points3D.txt": ""}, "colmap_model", "error", ["images.txt", "5"], "an image of camera 5, which is not listed")
folder_case("colmap_model/no_images.d", {"cameras.txt": model_cams, "points3D.txt": ""}, "colmap_model", "error",
            ["images"], "a model without images.txt or images.bin")
folder_case("colmap_model/points_garbage.d",
            {"cameras.txt": model_cams, "images.txt": model_imgs, "points3D.txt": "this is not a point\n"},
            "colmap_model", "error", ["points3D.txt"], "points3D.txt of prose")
folder_case("colmap_model/binary_good.d",
            {"cameras.bin": cameras_bin(), "images.bin": images_bin(image_rec(cam=1, n2d=0)),
             "points3D.bin": le("Q", 0)}, "colmap_model", "accepted", "a binary model of one image")

# ------------------------------------------------------------------ PLY
PLY = ("ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 2\nproperty float x\nproperty float y\n"
       "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
       "1 2 3 255 0 0\n4 5 6 0 255 0\n")
variants("ply", "cloud", "ply", PLY, "ply", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends (read, not 'no end_header')"),
    ("no_end_header", "end_header\n", "", "error", ["end_header"], "a header that never ends"),
    ("count_huge", "element vertex 2", "element vertex 1000000000000000", "error", [],
     "a vertex count of 1e15 with two vertices"),
    ("count_negative", "element vertex 2", "element vertex -2", "error", [], "a negative vertex count"),
    ("count_short", "element vertex 2", "element vertex 3", "error", [], "3 vertices claimed, 2 given"),
    ("no_x", "property float x\n", "", "error", ["x"], "vertices without an x property"),
    ("big_endian", "format ascii 1.0", "format binary_big_endian 1.0", "error", [], "big-endian binary with ASCII data"),
    ("unknown_format", "format ascii 1.0", "format utf16 1.0", "error", [], "a format PLY does not have"),
    ("value_text", "1 2 3 255", "1 two 3 255", "error", [], "a coordinate that is not a number"),
    ("few_values", "4 5 6 0 255 0\n", "4 5\n", "error", ["2 values, expected 6"], "a vertex line with 2 of its 6 values"),
    ("many_values", "4 5 6 0 255 0\n", "4 5 6 0 255 0 1\n", "error", ["7 values, expected 6"], "a vertex line with 7 values"),
    ("extra_lines", "4 5 6 0 255 0\n", "4 5 6 0 255 0\n7 8 9 0 0 255\n", "error", ["more data lines"],
     "3 vertex lines under a count of 2"),
    ("unknown_type", "property float y", "property quaternion y", "error", [], "a property type PLY does not have"),
    ("not_ply", "ply\n", "PLX\n", "error", [], "the magic line is not `ply`"),
    ("nan_point", "1 2 3 255", "nan 2 3 255", "error", [], "a NaN vertex"),
])


def ply_binary(count=2, claimed=None, cut=0):
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {count if claimed is None else claimed}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n").encode()
    body = b"".join(le("fff", i, i + 1, i + 2) for i in range(count))
    return head + (body[:-cut] if cut else body)


case("ply/binary_good.ply", ply_binary(), "ply", "accepted", "binary little-endian, two vertices")
case("ply/binary_cut.ply", ply_binary(cut=5), "ply", "error", [], "binary data cut short")
case("ply/binary_count_huge.ply", ply_binary(claimed=4611686018427387904), "ply", "error", [],
     "binary, 2^62 vertices claimed")
case("ply/binary_trailing.ply", ply_binary() + b"\x00" * 7, "ply", "error", ["7 bytes after the 2 vertices"],
     "7 bytes after the last vertex, no other element declared (a vertex count too small)")
case("ply/binary_mesh.ply", ply_binary().replace(b"end_header", b"element face 1\nproperty list uchar int vertex_indices\nend_header")
     + bytes([3]) + le("iii", 0, 1, 1), "ply", "accepted", "a mesh: vertices, then a face element (its data follows theirs)")
case("ply/element_first.ply", ply_binary().replace(b"element vertex", b"element camera 1\nproperty float f\nelement vertex"),
     "ply", "error", ["before `element vertex`"], "an element before the vertices (their data would be misread)")
case("ply/empty.ply", b"", "ply", "error", [], "0 bytes")

# ------------------------------------------------------------------ MAT-files
g = "mat"


def fixture(name):
    with open(os.path.join(FIXTURES, name), "rb") as f:
        return f.read()


basic, basic_z = fixture("basic.mat"), fixture("basic_z.mat")
case(f"{g}/basic.mat", basic, "mat", "accepted", "every class scipy writes, uncompressed")
case(f"{g}/basic_z.mat", basic_z, "mat", "accepted", "the same, compressed")
case(f"{g}/empty.mat", b"", "mat", "error", [], "0 bytes")
case(f"{g}/header_only.mat", basic[:128], "mat", "accepted", "the 128-byte header and no variable: a valid, empty file")
case(f"{g}/header_cut.mat", basic[:100], "mat", "error", [], "cut inside the header")
case(f"{g}/cut_half.mat", basic[:len(basic) // 2], "mat", "error", [], "cut in the middle of a variable")
case(f"{g}/z_cut_half.mat", basic_z[:len(basic_z) // 2], "mat", "error", [], "compressed, cut in the middle")
case(f"{g}/v73_hdf5.mat", b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan 1 00:00:00 2024 HDF5 schema 1.00 .".ljust(116)
     + b"\0" * 8 + le("H", 0x0200) + b"IM" + b"\x89HDF\r\n\x1a\n", "mat", "error", [], "a v7.3 (HDF5) file")
case(f"{g}/big_endian.mat", basic[:126] + b"MI" + basic[128:], "mat", "error", [], "a big-endian marker on little-endian data")
z = bytearray(basic_z)
z[136 + 10] ^= 0xFF  # inside the first compressed stream
case(f"{g}/z_corrupt.mat", bytes(z), "mat", "error", [], "a compressed variable whose zlib stream is damaged")
flip = bytearray(basic)
flip[128 + 4:128 + 8] = le("I", 0x7FFFFFF0)  # the first element claims 2 GB
case(f"{g}/element_size_huge.mat", bytes(flip), "mat", "error", [], "the first element claims 2 GB")
dims = bytearray(basic)
at = basic.find(le("ii", 2, 3))  # the dims of `d`, a 2x3 array
dims[at:at + 8] = le("ii", 2**30, 2**30)
case(f"{g}/dims_huge.mat", bytes(dims), "mat", "error", [], "an array claiming 2^30 x 2^30 elements")
case(f"{g}/not_mat.mat", b"%PDF-1.4\n" + b"x" * 200, "mat", "error", [], "a PDF renamed .mat")
case(f"{g}/random.mat", fixture("random.mat"), "mat", "accepted", "random arrays of every shape")

# GMU pose and box files, written with scipy like the authors' MATLAB files.
g = "gmu"


def mat_bytes(d):
    buf = io.BytesIO()
    savemat(buf, d)
    # scipy's header text holds the time of writing: a fixed one keeps the files stable.
    return b"MATLAB 5.0 MAT-file, written by tests/corpus/generate.py".ljust(116) + buf.getvalue()[116:]


def frames(rows):
    return mat_bytes({"frames": struct_array(["imgName", "Rw2c", "Tw2c"], rows)})


def frame(name="rgb_1.png", r=None, t=(0.0, 0.0, 1.0)):
    return {"imgName": name, "Rw2c": np.eye(3) if r is None else np.array(r, dtype=float), "Tw2c": np.array([t], dtype=float)}


case(f"{g}/poses_good.mat", frames([frame(), frame("rgb_2.png", t=(0.1, 0, 1))]), "gmu_poses", "accepted",
     "two frames, named fields")
case(f"{g}/poses_fixture_4fields.mat", fixture("gmu_pose_4fields.mat"), "gmu_poses", "accepted",
     "the authors' layout with four fields")
case(f"{g}/poses_t_nan.mat", frames([frame(t=(float("nan"), 0, 1))]), "gmu_poses", "error", ["Tw2c"], "a NaN translation")
case(f"{g}/poses_t_1e300.mat", frames([frame(t=(1e300, 0, 1))]), "gmu_poses", "error", ["Tw2c"], "a translation of 1e300")
case(f"{g}/poses_r_scaled.mat", frames([frame(r=np.eye(3) * 2)]), "gmu_poses", "error", ["Rw2c"],
     "a rotation scaled by 2 (not orthonormal)")
case(f"{g}/poses_r_zero.mat", frames([frame(r=np.zeros((3, 3)))]), "gmu_poses", "error", ["Rw2c"], "a zero rotation")
case(f"{g}/poses_r_2x2.mat", frames([frame(r=np.eye(2))]), "gmu_poses", "error", [], "a 2x2 rotation")
case(f"{g}/poses_no_frames.mat", mat_bytes({"poses": np.eye(3)}), "gmu_poses", "error", ["frames"],
     "a file without the `frames` variable")
case(f"{g}/poses_name_number.mat",
     mat_bytes({"frames": struct_array(["imgName", "Rw2c", "Tw2c"], [{"imgName": 7.0, "Rw2c": np.eye(3),
                                                                       "Tw2c": np.zeros((1, 3))}])}),
     "gmu_poses", "error", [], "an image name that is a number")
case(f"{g}/poses_cut.mat", frames([frame()])[:300], "gmu_poses", "error", [], "a pose file cut short")
case(f"{g}/boxes_fixture.mat", fixture("gmu_boxes.mat"), "gmu_boxes", "accepted", "the authors' box layout")
case(f"{g}/boxes_no_bboxes.mat", mat_bytes({"boxes": np.zeros((2, 4))}), "gmu_boxes", "error", ["bboxes"],
     "a file without `bboxes`")
case(f"{g}/boxes_cut.mat", fixture("gmu_boxes.mat")[:200], "gmu_boxes", "error", [], "a box file cut short")
case(f"{g}/scales_good.txt", "0.97\n1.02\n", "gmu_scale", "accepted", "scene 1's scale on line 1")
case(f"{g}/scales_nan.txt", "NaN\n1.02\n", "gmu_scale", "error", ["line 1"], "a NaN scale")
case(f"{g}/scales_zero.txt", "0\n", "gmu_scale", "error", ["line 1"], "a zero scale")
case(f"{g}/scales_negative.txt", "-6.2\n", "gmu_scale", "accepted",
     "a negative scale: the authors' mirrored reconstructions; its magnitude is used")
case(f"{g}/scales_1e300.txt", "1e300\n", "gmu_scale", "error", ["line 1"], "a scale of 1e300")
case(f"{g}/scales_text.txt", "about one\n", "gmu_scale", "error", ["line 1"], "a scale in words")
case(f"{g}/scales_short.txt", "", "gmu_scale", "accepted",
     "no line for scene 1: the scene has no scale (the poses are used as they are)")

# Washington v1 boxes.
g = "washington"


def v1(recs_per_frame):
    c = np.empty((1, len(recs_per_frame)), dtype=object)
    for i, recs in enumerate(recs_per_frame):
        c[0, i] = struct_array(["category", "instance", "top", "bottom", "left", "right"], recs) if recs else np.zeros((0, 0))
    return mat_bytes({"bboxes": c})


def box(cat="bowl", inst=1.0, top=10.0, bottom=40.0, left=20.0, right=60.0):
    return {"category": cat, "instance": inst, "top": top, "bottom": bottom, "left": left, "right": right}


case(f"{g}/v1_good.mat", v1([[box()], [], [box("cap", 2.0)]]), "washington_v1_boxes", "accepted",
     "three frames, one without boxes")
case(f"{g}/v1_instance_negative.mat", v1([[box(inst=-1.0)]]), "washington_v1_boxes", "error", ["instance"],
     "a negative instance number")
case(f"{g}/v1_instance_fraction.mat", v1([[box(inst=1.5)]]), "washington_v1_boxes", "error", ["instance"],
     "an instance number of 1.5")
case(f"{g}/v1_top_nan.mat", v1([[box(top=float("nan"))]]), "washington_v1_boxes", "error", ["top"], "a NaN edge")
case(f"{g}/v1_top_1e308.mat", v1([[box(top=1.34826985e308)]]), "washington_v1_boxes", "error", ["beyond 1e6 pixels"],
     "a top edge of 1.3e308: finite as a double, infinite as the f32 box (found by the fuzz target)")
case(f"{g}/v1_category_number.mat", v1([[box(cat=3.0)]]), "washington_v1_boxes", "error", ["category"],
     "a category that is a number")
case(f"{g}/v1_no_bboxes.mat", mat_bytes({"boxes": np.zeros(3)}), "washington_v1_boxes", "error", ["bboxes"],
     "no `bboxes` variable")
case(f"{g}/v1_not_cell.mat", mat_bytes({"bboxes": np.zeros((2, 4))}), "washington_v1_boxes", "error", ["cell"],
     "`bboxes` a matrix, not a cell per frame")

# ------------------------------------------------------------------ VOC XML
VOC = ("<annotation><size><width>64</width><height>48</height></size><object><name>red_bull</name>"
       "<bndbox><xmin>1</xmin><ymin>2</ymin><xmax>30</xmax><ymax>40</ymax></bndbox></object></annotation>")
variants("voc", "boxes", "xml", VOC, "voc", [
    ("no_objects", "<object><name>red_bull</name><bndbox><xmin>1</xmin><ymin>2</ymin><xmax>30</xmax><ymax>40</ymax></bndbox></object>",
     "", "accepted", [], "an image without objects"),
    ("no_bndbox", "<bndbox><xmin>1</xmin><ymin>2</ymin><xmax>30</xmax><ymax>40</ymax></bndbox>", "", "error", [],
     "an object without a box"),
    ("no_name", "<name>red_bull</name>", "", "error", [], "an object without a name"),
    ("xmin_text", "<xmin>1</xmin>", "<xmin>one</xmin>", "error", ["xmin"], "a coordinate in words"),
    ("xmin_nan", "<xmin>1</xmin>", "<xmin>NaN</xmin>", "error", ["xmin"], "a NaN coordinate"),
    ("inverted", "<xmax>30</xmax>", "<xmax>0</xmax>", "error", [], "xmax left of xmin"),
    ("unclosed", "</annotation>", "", "error", [], "the root element never closed"),
    ("not_xml", "<annotation>", "annotation: {", "error", [], "not XML"),
])
case("voc/empty.xml", "", "voc", "error", [], "0 bytes")



def gmu_folder(objects, image=True, depth=True, extra=None):
    """A GMU Kitchens root with one scene of one 100x80 frame and its VOC boxes."""
    sc = "GMU_Kitchens/gmu_scene_001/"
    obj = "".join(f"<object><name>{n}</name><bndbox><xmin>{b[0]}</xmin><ymin>{b[1]}</ymin><xmax>{b[2]}</xmax>"
                  f"<ymax>{b[3]}</ymax></bndbox></object>" for n, b in objects)
    files = {sc + "Annotations/rgb_1.xml": f"<annotation><size><width>100</width><height>80</height></size>{obj}</annotation>"}
    if image:
        files[sc + "Images/rgb_1.png"] = rgb_png(100, 80)
    if depth:
        files[sc + "Depths/depth_1.png"] = depth_png(100, 80)
    files.update(extra or {})
    return files


g = "gmu_scene"
folder_case(f"{g}/good.d", gmu_folder([("red_bull", (11, 11, 30, 40))]), "gmu_scene", "accepted",
            "one frame, one box inside the image")
folder_case(f"{g}/box_overhang.d", gmu_folder([("red_bull", (-1, 11, 40, 82))]), "gmu_scene", "warning",
            ["rgb_1.xml", "red_bull", "clipped"], "a box 2 px over the left and bottom edges: clipped, with a warning")
folder_case(f"{g}/box_far_out.d", gmu_folder([("red_bull", (11, 11, 30, 40)), ("pringles_bbq", (61, 11, 400, 40))]),
            "gmu_scene", "warning", ["pringles_bbq", "left out"], "a box 300 px beyond the image: left out, with a warning")
folder_case(f"{g}/box_1e30.d", gmu_folder([("red_bull", (1, 1, "1e30", 10))]), "gmu_scene", "warning",
            ["red_bull", "left out"], "a box edge at 1e30 (lowered recall silently): left out, with a warning")
folder_case(f"{g}/box_nan.d", gmu_folder([("red_bull", (1, 1, "NaN", 10))]), "gmu_scene", "error",
            ["rgb_1.xml", "not finite"], "a NaN box edge")
folder_case(f"{g}/no_images.d", gmu_folder([], image=False, extra={"GMU_Kitchens/gmu_scene_001/Images": None}),
            "gmu_scene", "error", ["Images"], "a scene with an empty Images folder")
folder_case(f"{g}/image_empty.d", gmu_folder([], extra={"GMU_Kitchens/gmu_scene_001/Images/rgb_2.png": b""}),
            "gmu_scene", "warning", ["rgb_2.png"], "a 0-byte image beside a good one")

# ------------------------------------------------------------------ Kinect colour calibration
CALIB = ("%YAML:1.0\nwidth: 1920\nheight: 1080\ncameraMatrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
         "   data: [ 1047.76, 0., 959.26, 0., 1051.17, 529.11, 0., 0., 1. ]\n")
variants("calib", "calib_color", "yaml", CALIB, "calib", [
    ("fx_zero", "1047.76,", "0.,", "error", ["fx 0"], "a zero focal length"),
    ("fx_nan", "1047.76,", "nan,", "error", [], "a NaN focal length"),
    ("data_short", ", 0., 0., 1. ]", " ]", "error", ["6 values"], "a 3x3 matrix of 6 values"),
    ("data_text", "959.26", "centre", "error", ["not a number"], "a matrix entry in words"),
    ("no_data", "   data: [ 1047.76, 0., 959.26, 0., 1051.17, 529.11, 0., 0., 1. ]\n", "", "error", ["data"],
     "a camera matrix without data"),
    ("width_zero", "width: 1920", "width: 0", "error", ["image size"], "a zero image width"),
    ("width_text", "width: 1920", "width: wide", "error", ["width"], "a width in words"),
    ("no_matrix", "cameraMatrix: !!opencv-matrix", "distortion: !!opencv-matrix", "error", ["fx, fy, cx, cy"],
     "neither a camera matrix nor fx/fy/cx/cy keys"),
])
case("calib/plain_keys.yaml", "fx: 525\nfy: 525\ncx: 319.5\ncy: 239.5\n", "calib", "accepted",
     "plain fx/fy/cx/cy keys")
case("calib/empty.yaml", "", "calib", "error", [], "0 bytes")

# ------------------------------------------------------------------ TUM
TRAJ = "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n1.0 0.1 0.2 0.3 0 0 0 1\n1.1 0.1 0.2 0.35 0 0 0.0499792 0.9987503\n"
variants("tum", "groundtruth", "txt", TRAJ, "tum_trajectory", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends"),
    ("quat_tiny", "1.0 0.1 0.2 0.3 0 0 0 1", "1.0 0.1 0.2 0.3 0 0 0 0.000002", "error", ["line 3"],
     "a quaternion of norm 2e-6 (passes a 1e-6 zero test)"),
    ("quat_zero", "0 0 0 1\n", "0 0 0 0\n", "error", ["line 3"], "a zero quaternion"),
    ("t_nan", "1.0 0.1 0.2 0.3", "1.0 NaN 0.2 0.3", "error", ["line 3"], "a NaN translation"),
    ("t_1e300", "1.0 0.1 0.2 0.3", "1.0 1e300 0.2 0.3", "error", ["line 3"], "a translation of 1e300"),
    ("seven_fields", "1.0 0.1 0.2 0.3 0 0 0 1", "1.0 0.1 0.2 0.3 0 0 1", "error", ["line 3"], "7 of 8 fields"),
    ("stamp_text", "1.0 0.1", "one 0.1", "error", ["line 3"], "a timestamp in words"),
    ("stamp_nan", "1.1 0.1", "nan 0.1", "error", ["line 4"], "a NaN timestamp"),
    ("only_comments", "1.0 0.1 0.2 0.3 0 0 0 1\n1.1 0.1 0.2 0.35 0 0 0.0499792 0.9987503\n", "", "error", [],
     "a trajectory without a pose"),
])
LIST = "# color images\n# timestamp filename\n1.0 rgb/1.0.png\n1.1 rgb/1.1.png\n"
variants("tum", "rgb", "txt", LIST, "tum_list", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends"),
    ("one_field", "1.1 rgb/1.1.png", "1.1", "error", ["line 4"], "a timestamp without a file"),
    ("stamp_text", "1.0 rgb", "first rgb", "error", ["line 3"], "a timestamp in words"),
    ("stamp_inf", "1.0 rgb", "inf rgb", "error", ["line 3"], "an infinite timestamp"),
])
case("tum/rgb_empty.txt", "", "tum_list", "error", ["no files listed"], "an empty list")
case("tum/rgb_comments.txt", "# color images\n# timestamp filename\n", "tum_list", "error", ["no files listed"],
     "a list of comments only")


def tum_folder(rgb_list=None, depth_list=None, gt=None, images=True, extra=None):
    files = {
        "rgb.txt": rgb_list if rgb_list is not None else "1.0 rgb/1.0.png\n1.1 rgb/1.1.png\n",
        "depth.txt": depth_list if depth_list is not None else "1.0 depth/1.0.png\n1.1 depth/1.1.png\n",
    }
    if gt is not False:
        files["groundtruth.txt"] = gt if gt is not None else "1.0 0 0 0 0 0 0 1\n1.1 0 0 0.05 0 0 0 1\n"
    if images:
        for t in ("1.0", "1.1"):
            files[f"rgb/{t}.png"] = rgb_png()
            files[f"depth/{t}.png"] = depth_png()
    files.update(extra or {})
    return files


g = "tum_sequence"
folder_case(f"{g}/rgbd_dataset_freiburg1_good.d", tum_folder(), "tum_sequence", "accepted",
            "two frames with poses; Freiburg 1 intrinsics from the folder name")
folder_case(f"{g}/rgbd_dataset_freiburg1_escape.d", tum_folder(rgb_list="1.0 ../../../../etc/passwd\n"), "tum_sequence",
            "error", ["rgb.txt", "not a path inside the dataset folder"], "a list naming a file outside the dataset")
folder_case(f"{g}/rgbd_dataset_freiburg1_absolute.d", tum_folder(depth_list="1.0 /etc/passwd\n"), "tum_sequence",
            "error", ["depth.txt", "not a path inside the dataset folder"], "a list naming an absolute path")
folder_case(f"{g}/rgbd_dataset_freiburg1_no_depth_list.d", {k: v for k, v in tum_folder().items() if k != "depth.txt"},
            "tum_sequence", "error", ["depth.txt"], "no depth.txt")
folder_case(f"{g}/rgbd_dataset_freiburg1_unmatched.d", tum_folder(depth_list="1.0 depth/1.0.png\n"), "tum_sequence",
            "warning", ["1 colour images have no depth"], "a colour image without depth: left out, with a warning")
folder_case(f"{g}/rgbd_dataset_freiburg1_far_apart.d", tum_folder(depth_list="9.0 depth/1.0.png\n"), "tum_sequence",
            "error", ["depth.txt"], "no depth within the time limit of any colour image")
folder_case(f"{g}/rgbd_dataset_freiburg1_gt_nan.d", tum_folder(gt="1.0 NaN 0 0 0 0 0 1\n"), "tum_sequence", "error",
            ["groundtruth.txt", "line 1"], "a NaN pose in the ground truth")
folder_case(f"{g}/rgbd_dataset_freiburg1_image_garbage.d",
            tum_folder(extra={"rgb/1.0.png": b"not a png at all"}), "tum_sequence", "error", ["1.0.png"],
            "the first colour image is not an image")
folder_case(f"{g}/rgbd_dataset_unknown_sensor.d", tum_folder(), "tum_sequence", "error",
            ["does not say the sensor"], "a folder name without freiburg<k>: the intrinsics are not known")

# ------------------------------------------------------------------ Redwood
LOG = "0 0 1\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 1 2\n1 0 0 0.6\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"
variants("redwood", "trajectory", "log", LOG, "redwood_log", [
    ("crlf", "\n", "\r\n", "accepted", [], "CRLF line ends"),
    ("bottom_row", "0 0 0 1\n1 1 2", "0 0 1 1\n1 1 2", "error", ["line 5"], "a bottom row that is not 0 0 0 1"),
    ("scaled", "1 0 0 0.5\n0 1 0 0\n0 0 1 0", "2 0 0 0.5\n0 2 0 0\n0 0 2 0", "error", ["line 2"],
     "a rotation scaled by 2"),
    ("t_nan", "1 0 0 0.5", "1 0 0 NaN", "error", ["line 2"], "a NaN translation"),
    ("t_1e300", "1 0 0 0.5", "1 0 0 1e300", "error", ["line 2"], "a translation of 1e300"),
    ("metadata_two", "0 0 1\n", "0 0\n", "error", ["line 1"], "a metadata line of 2 numbers"),
    ("metadata_text", "0 0 1\n", "zero 0 1\n", "error", ["line 1"], "metadata in words"),
    ("cut", "1 1 2\n1 0 0 0.6\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "1 1 2\n1 0 0 0.6\n", "error", [],
     "the last block cut after one matrix row"),
    ("row_short", "0 1 0 0\n0 0 1 0\n0 0 0 1\n1 1 2", "0 1 0\n0 0 1 0\n0 0 0 1\n1 1 2", "error", ["line 3"],
     "a matrix row of 3 numbers"),
])
case("redwood/trajectory_empty.log", "", "redwood_log", "error", ["no"], "an empty trajectory.log")


def redwood_folder(log=LOG, colors=2, depths=2, extra=None):
    files = {"trajectory.log": log}
    for i in range(colors):
        files[f"image/{i:06}.png"] = rgb_png()
    for i in range(depths):
        files[f"depth/{i:06}.png"] = depth_png()
    files.update(extra or {})
    return files


g = "redwood_sequence"
folder_case(f"{g}/good.d", redwood_folder(), "redwood_sequence", "accepted", "two frames, two poses")
folder_case(f"{g}/count_mismatch.d", redwood_folder(depths=1), "redwood_sequence", "error", ["1 depth images for 2"],
            "one depth image for two colour images")
folder_case(f"{g}/no_depth.d", redwood_folder(depths=0, extra={"depth": None}), "redwood_sequence", "error",
            ["depth"], "no depth images")
folder_case(f"{g}/extra_block.d", redwood_folder(log=LOG + "2 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
            "redwood_sequence", "warning", ["blocks name frames this sequence does not have"],
            "a trajectory block for a frame the folder does not have")
folder_case(f"{g}/log_empty.d", redwood_folder(log=""), "redwood_sequence", "error", ["trajectory.log"],
            "an empty trajectory.log")

# ------------------------------------------------------------------ PBM masks (BigBird)
def pbm_p4(w=10, h=3):
    row = (w + 7) // 8
    return f"P4\n# mask\n{w} {h}\n".encode() + bytes([0b10100000] * row * h)


g = "pbm"
case(f"{g}/mask_good.pbm", pbm_p4(), "pbm", "accepted", "a P4 mask 10x3")
case(f"{g}/mask_p1.pbm", "P1\n4 2\n0 1 1 0\n1 0 0 1\n", "pbm", "accepted", "an ASCII P1 mask")
case(f"{g}/mask_magic.pbm", b"P5" + pbm_p4()[2:], "pbm", "error", ["P1 or P4"], "a PGM magic number")
case(f"{g}/mask_huge.pbm", b"P4\n100000000 100000000\n" + b"\0" * 10, "pbm", "error", [],
     "a 1e8 x 1e8 mask claimed in 33 bytes")
case(f"{g}/mask_cut.pbm", pbm_p4()[:-2], "pbm", "error", [], "pixel data cut short")
case(f"{g}/mask_zero.pbm", b"P4\n0 0\n", "pbm", "error", [], "a 0x0 mask")
case(f"{g}/mask_dims_text.pbm", b"P4\nwide 3\n", "pbm", "error", [], "a width in words")
case(f"{g}/mask_no_header.pbm", b"P4", "pbm", "error", [], "the header ends after the magic number")
case(f"{g}/mask_p1_bad_pixel.pbm", "P1\n2 1\n0 7\n", "pbm", "error", [], "an ASCII pixel that is neither 0 nor 1")

# ------------------------------------------------------------------ images
g = "images"
good_png, good_jpeg = rgb_png(), jpeg()
case(f"{g}/rgb_good.png", good_png, "rgb_image", "accepted", "an 8x6 RGB PNG")
case(f"{g}/rgb_good.jpg", good_jpeg, "rgb_image", "accepted", "a 16x16 JPEG")
case(f"{g}/rgb_jpeg_half.jpg", good_jpeg[:len(good_jpeg) // 2], "rgb_image", "error", ["cut short"],
     "a JPEG cut at 50% (the decoder would fill grey)")
case(f"{g}/rgb_png_cut.png", good_png[:len(good_png) - 20], "rgb_image", "error", [], "a PNG cut in its data")
case(f"{g}/rgb_empty.png", b"", "rgb_image", "error", [], "0 bytes")
case(f"{g}/rgb_text.png", "this is a text file\n", "rgb_image", "error", [], "text named .png")
ihdr_huge = bytearray(good_png)
ihdr_huge[16:24] = struct.pack(">II", 1000000, 1000000)
ihdr_huge[29:33] = struct.pack(">I", zlib.crc32(bytes(ihdr_huge[12:29])) & 0xFFFFFFFF)
case(f"{g}/rgb_png_dims_huge.png", bytes(ihdr_huge), "rgb_image", "error", [],
     "a PNG header claiming 1e6 x 1e6 pixels (3 TB) in 150 bytes")
crc = bytearray(good_png)
crc[30] ^= 0xFF
case(f"{g}/rgb_png_bad_crc.png", bytes(crc), "rgb_image", "error", [], "a PNG whose header checksum is wrong")
case(f"{g}/depth_good.png", depth_png(), "depth_image", "accepted", "a 16-bit depth PNG (mm)")
case(f"{g}/depth_8bit.png", rgb_png(), "depth_image", "error", [], "an 8-bit RGB PNG given as depth")
case(f"{g}/depth_cut.png", depth_png()[:40], "depth_image", "error", [], "a depth PNG cut short")
case(f"{g}/depth_empty.png", b"", "depth_image", "error", [], "0 bytes")


def safetensors(header, data=b""):
    h = header.encode()
    return le("Q", len(h)) + h + data


ok_tensor = np.arange(6, dtype=np.float32).tobytes()
case(f"{g}/depth_good.safetensors",
     safetensors('{"depth":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]}}', ok_tensor), "depth_image",
     "accepted", "a 2x3 float32 depth tensor")
case(f"{g}/depth_header_huge.safetensors", le("Q", 2**62) + b"{}", "depth_image", "error", [],
     "a header length of 2^62")
case(f"{g}/depth_shape_lies.safetensors",
     safetensors('{"depth":{"dtype":"F32","shape":[2000,3000],"data_offsets":[0,24]}}', ok_tensor), "depth_image",
     "error", [], "a shape of 6e6 values over 24 bytes")
case(f"{g}/depth_offsets_out.safetensors",
     safetensors('{"depth":{"dtype":"F32","shape":[2,3],"data_offsets":[0,2400]}}', ok_tensor), "depth_image",
     "error", [], "data offsets past the end of the file")
case(f"{g}/depth_no_tensor.safetensors",
     safetensors('{"rgb":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]}}', ok_tensor), "depth_image", "error",
     ["depth"], "no tensor named depth")
case(f"{g}/depth_wrong_rank.safetensors",
     safetensors('{"depth":{"dtype":"F32","shape":[6],"data_offsets":[0,24]}}', ok_tensor), "depth_image", "error",
     ["shape"], "a depth tensor of rank 1")
case(f"{g}/depth_header_json.safetensors", safetensors('{"depth": [1, 2', b""), "depth_image", "error", [],
     "a header that is not JSON")

# ------------------------------------------------------------------ experiment files
SMOKE = """[experiment]
name = "corpus"
seed = 0

[dataset]
kind = "builtin"
preset = "tiny"

[poses]
kind = "dataset"

[fusion]
voxel_size_m = 0.01
max_depth_m = 4.0

[planes]
kind = "hough"

[clusterer]
kind = "mean_shift"

[[proposals]]
kind = "multi_view"
"""
variants("experiment", "exp", "toml", SMOKE, "experiment", [
    ("syntax", "seed = 0", "seed = = 0", "error", [], "a TOML syntax error"),
    ("unknown_key", "seed = 0", "seed = 0\nseeed = 1", "error", ["seeed"], "a misspelt key"),
    ("unknown_section", "[poses]", "[posse]", "error", ["posse"], "a misspelt section"),
    ("seed_text", "seed = 0", 'seed = "zero"', "error", ["seed"], "a seed in words"),
    ("seed_negative", "seed = 0", "seed = -1", "error", ["seed"], "a negative seed"),
    ("no_experiment", '[experiment]\nname = "corpus"\nseed = 0\n', "", "error", ["experiment"],
     "no [experiment] section"),
    ("unknown_dataset_kind", 'kind = "builtin"', 'kind = "kitchens"', "error", ["kitchens"], "a dataset kind that does not exist"),
    ("unknown_preset", 'preset = "tiny"', 'preset = "huge"', "error", ["huge", "expected one of `tiny`"],
     "a built-in preset that does not exist (said once: 'one of', not 'one of one of')"),
    ("unknown_planes", 'kind = "hough"', 'kind = "hugh"', "error", ["hugh"], "a plane detector that does not exist"),
    ("voxel_tiny", "voxel_size_m = 0.01", "voxel_size_m = 1e-11", "error", ["voxel_size_m` = 1e-11", "from 0.0001 m"],
     "a voxel of 1e-11 m (overflowed the voxel keys)"),
    ("voxel_nan", "voxel_size_m = 0.01", "voxel_size_m = nan", "error", ["voxel_size_m"], "a NaN voxel"),
    ("voxel_negative", "voxel_size_m = 0.01", "voxel_size_m = -0.01", "error", ["voxel_size_m"], "a negative voxel"),
    ("depth_inf", "max_depth_m = 4.0", "max_depth_m = inf", "error", ["max_depth_m"], "an infinite depth limit"),
    ("phi_huge", '[planes]\nkind = "hough"\n', '[planes]\nkind = "ransac"\n[planes.hough]\nphi_num = 1000000000000\n',
     "error", ["phi_num"], "a Hough size of 1e12 for the inactive detector (allocated 4 TB)"),
    ("theta_huge", '[planes]\nkind = "hough"\n', '[planes]\nkind = "hough"\n[planes.hough]\ntheta_num = 4000000000\n',
     "error", ["theta_num"], "4e9 Hough theta bins"),
    ("rho_tiny", '[planes]\nkind = "hough"\n', '[planes]\nkind = "hough"\n[planes.hough]\nrho_step_m = 1e-300\n',
     "error", ["rho_step_m` = 1e-300"], "a rho step of 1e-300 (saturated the bins)"),
    ("stride_wraps", "[fusion]\n", "[fusion]\npixel_stride = 4294967297\n", "error", ["pixel_stride"],
     "a pixel stride that wrapped to 1 as u32"),
    ("max_frames_huge", 'preset = "tiny"', 'preset = "tiny"\nmax_frames = 1e30', "error", ["max_frames"],
     "max_frames = 1e30"),
    ("no_proposals", '[[proposals]]\nkind = "multi_view"\n', "", "error", ["proposals"], "no proposal method"),
    ("unknown_proposals", 'kind = "multi_view"', 'kind = "multiview"', "error", ["multiview"],
     "a proposal method that does not exist"),
    ("bigbird", 'kind = "builtin"\npreset = "tiny"', 'kind = "bigbird"\npath = "."', "error", ["bigbird"],
     "BigBird, which has no poses to run on: refused with the reason"),
    ("clusterer_subtable", '[clusterer]\nkind = "mean_shift"\n',
     '[clusterer]\nkind = "mean_shift"\n[clusterer.meanshift]\nmin_points = 50\n', "error",
     ["clusterer.meanshift", "did you mean [clusterer.mean_shift]"], "a misspelt clusterer subtable"),
    ("clusterer_subtable_both", '[clusterer]\nkind = "mean_shift"\n',
     '[clusterer]\nkind = "mean_shift"\n[clusterer.mean_shift]\nmin_points = 5\n[clusterer.meanshift]\nmin_points = 50\n',
     "error", ["did you mean [clusterer.mean_shift]"],
     "a misspelt subtable beside the right one (said 'not both' before)"),
    ("dataset_path_missing", 'kind = "builtin"\npreset = "tiny"', 'kind = "tum_rgbd"\npath = "/nonexistent/countertop-corpus"',
     "error", ["/nonexistent/countertop-corpus"], "a dataset folder that does not exist"),
    ("string_for_number", "max_depth_m = 4.0", 'max_depth_m = "4"', "error", ["max_depth_m"], "a number in quotes"),
])
case("experiment/empty.toml", "", "experiment", "error", ["experiment"], "an empty file")
case("experiment/binary.toml", b"\x00\xff\xfe\x01garbage", "experiment", "error", [], "binary bytes")
case("experiment/long_key.toml", SMOKE.replace("seed = 0", "seed = 0\n" + "k" * 100000 + " = 1"), "experiment",
     "error", ["..."], "a 100 kB unknown key (cut in the message, not echoed whole)")


def main():
    manifest = ["# The malformed-input corpus: one entry per file or `.d` folder. Written by generate.py;",
                "# checked by tests/tests/corpus.rs. expect: error (naming the file and saying each of",
                "# `says`) | warning (each of `says` in a warning) | accepted (no error, no warning).", ""]
    for path, reader, expect, says, why in CASES:
        manifest += ["[[case]]", f"path = {toml_str(path)}", f"reader = {toml_str(reader)}", f'expect = "{expect}"']
        if says:
            manifest.append("says = [" + ", ".join(toml_str(s) for s in says) + "]")
        manifest += [f"why = {toml_str(why)}", ""]
    with open(os.path.join(ROOT, "expected.toml"), "w") as f:
        f.write("\n".join(manifest))
    print(f"{len(CASES)} cases")


main()
