#!/usr/bin/env python3
"""Regenerates the malformed-input corpus in this folder.

Run from anywhere: python3 tests/malformed/gen.py. It rewrites every *.y4m
here and expected.txt, the table tests/malformed.rs checks each file against:

    name <TAB> ok  <TAB> frames
    name <TAB> err <TAB> frames written before the error <TAB> message part

Pictures are cut from the committed carphone sample, so the bytes are real
video, not zeros. Each file is small (the largest is a few hundred bytes).
"""
import os

HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLE = os.path.join(HERE, "..", "..", "samples", "carphone_qcif_30f.y4m")
W0, H0 = 176, 144


def sample_frames(n):
    data = open(SAMPLE, "rb").read()
    pos = data.index(b"\n") + 1
    size = W0 * H0 * 3 // 2
    out = []
    for _ in range(n):
        assert data[pos:pos + 6] == b"FRAME\n"
        pos += 6
        out.append(data[pos:pos + size])
        pos += size
    return out


FRAMES = sample_frames(3)


def crop(plane, pw, x, y, w, h):
    return b"".join(plane[(y + r) * pw + x:(y + r) * pw + x + w] for r in range(h))


def picture(k, w, h, layout="420", depth=8):
    """Frame k of the sample, cropped to w x h in the given layout."""
    f = FRAMES[k % len(FRAMES)]
    y = f[:W0 * H0]
    u = f[W0 * H0:W0 * H0 + W0 * H0 // 4]
    v = f[W0 * H0 + W0 * H0 // 4:]
    # An area with detail (the face), not the flat corner.
    x0, y0 = 64, 40
    planes = [crop(y, W0, x0, y0, w, h)]
    if layout != "mono":
        cw = {"420": (w + 1) // 2, "422": (w + 1) // 2, "444": w}[layout]
        ch = {"420": (h + 1) // 2, "422": h, "444": h}[layout]
        for p in (u, v):
            # Chroma from the 4:2:0 planes, repeated as the layout needs.
            rows = []
            for r in range(ch):
                sr = (r if layout == "420" else r // 2) + y0 // 2
                row = bytes(p[sr * (W0 // 2) + (c if layout != "444" else c // 2) + x0 // 2]
                            for c in range(cw))
                rows.append(row)
            planes.append(b"".join(rows))
    raw = b"".join(planes)
    if depth > 8:
        shift = depth - 8
        raw = b"".join(((b << shift) | (b & ((1 << shift) - 1))).to_bytes(2, "little") for b in raw)
    return raw


def stream(header, frames, marker=b"FRAME\n"):
    return header + b"".join(marker + f for f in frames)


files = {}   # name -> bytes
expect = {}  # name -> (kind, frames, substring)


def add(name, data, kind, frames=0, want=""):
    assert name not in files, name
    files[name] = data
    expect[name] = (kind, frames, want)


# -- The base stream: 8x6 4:2:0, two frames, 39 + 2 * 78 = 195 bytes. -------
HDR = b"YUV4MPEG2 W8 H6 F30:1 Ip A1:1 C420jpeg\n"
BASE = stream(HDR, [picture(0, 8, 6), picture(1, 8, 6)])
FRAME_LEN = 6 + 8 * 6 + 2 * 4 * 3
assert len(BASE) == len(HDR) + 2 * FRAME_LEN
add("base_8x6_420_2f.y4m", BASE, "ok", 2)

# Every prefix at a stride of 8, plus the cuts at and around each boundary.
cuts = set(range(0, len(BASE), 8))
for b in (len(HDR), len(HDR) + FRAME_LEN):
    cuts |= {b - 1, b, b + 1, b + 3, b + 5, b + 6, b + 7}
cuts |= {9, 10}
for cut in sorted(cuts):
    name = f"prefix_{cut:03d}.y4m"
    if cut == 0:
        add(name, b"", "err", 0, "the input is empty")
    elif cut < len(HDR):
        add(name, BASE[:cut], "err", 0, "newline")
    else:
        whole, rest = divmod(cut - len(HDR), FRAME_LEN)
        if rest == 0:
            add(name, BASE[:cut], "ok", whole)
        else:
            add(name, BASE[:cut], "err", whole, f"frame {whole} is truncated")

# -- Magic and header line. ------------------------------------------------
body = stream(b"", [picture(0, 8, 6)])
add("magic_riff.y4m", b"RIFF\x24\x00\x00\x00WAVEfmt \x10\x00\x00\x00", "err", 0, "not a YUV4MPEG2")
add("magic_yuv4mpeg1.y4m", b"YUV4MPEG W8 H6\n" + body, "err", 0, "not a YUV4MPEG2")
add("magic_lowercase.y4m", b"yuv4mpeg2 W8 H6\n" + body, "err", 0, "not a YUV4MPEG2")
add("magic_no_space.y4m", b"YUV4MPEG2W8 H6\n" + body, "err", 0, "no space after")
add("magic_only.y4m", b"YUV4MPEG2", "err", 0, "newline")
add("header_no_newline.y4m", b"YUV4MPEG2 W8 H6 C420jpeg", "err", 0, "newline")
add("header_crlf.y4m", b"YUV4MPEG2 W8 H6 C420jpeg\r\n" + body, "err", 0, "0x0D")
add("header_tab.y4m", b"YUV4MPEG2 W8\tH6\n" + body, "err", 0, "0x09")
add("header_utf8.y4m", "YUV4MPEG2 W8 H6 X\u00e9t\u00e9\n".encode() + body, "err", 0, "0xC3")
add("header_nul.y4m", b"YUV4MPEG2 W8 H6\x00\n" + body, "err", 0, "0x00")
add("header_escape.y4m", b"YUV4MPEG2 W8 H6 X\x1b[2J\n" + body, "err", 0, "0x1B")
add("header_blank_line_first.y4m", b"\nYUV4MPEG2 W8 H6\n" + body, "err", 0, "not a YUV4MPEG2")
add("header_double_spaces.y4m", b"YUV4MPEG2  W8   H6  C420jpeg \n" + body, "ok", 1)

# -- W and H. ---------------------------------------------------------------
for name, wh, want in [
    ("w_zero", b"W0 H6", "positive"),
    ("h_zero", b"W8 H0", "positive"),
    ("w_negative", b"W-8 H6", "positive"),
    ("h_negative", b"W8 H-6", "positive"),
    ("w_not_a_number", b"Wabc H6", "positive"),
    ("w_empty", b"W H6", "positive"),
    ("w_fraction", b"W8.5 H6", "positive"),
    ("w_missing", b"H6", "no width"),
    ("h_missing", b"W8", "no height"),
    ("w_twice", b"W8 H6 W8", "W is given twice"),
    ("wh_4294967296_444", b"W4294967296 H4294967296 C444", "exceeds the limit"),
    ("w_u64_max", b"W18446744073709551615 H1", "exceeds the limit"),
    ("w_over_u64", b"W18446744073709551616 H1", "positive"),
    ("w_65536_h_65536", b"W65536 H65536", "exceeds the limit"),
    ("wh_8193_square", b"W8193 H8193", "exceeds the limit"),
]:
    add(f"{name}.y4m", b"YUV4MPEG2 " + wh + b"\n" + body, "err", 0, want)

# -- C tags. ----------------------------------------------------------------
for name, c, want in [
    ("c_411", b"C411", "unsupported colour space C411"),
    ("c_444alpha", b"C444alpha", "unsupported colour space"),
    ("c_empty", b"C", "unsupported colour space"),
    ("c_unknown_word", b"Crgb", "unsupported colour space"),
    ("c_depth_8_suffix", b"C420p8", "bit depth"),
    ("c_depth_17", b"C444p17", "bit depth"),
    ("c_depth_empty", b"C422p", "unsupported colour space"),
    ("c_mono7", b"Cmono7", "bit depth"),
    ("c_twice_contradictory", b"C420jpeg C444", "given twice"),
    ("c_twice_same", b"C420jpeg C420jpeg", "given twice"),
]:
    add(f"{name}.y4m", b"YUV4MPEG2 W8 H6 " + c + b"\n" + body, "err", 0, want)

# -- Other tags. ------------------------------------------------------------
for name, t, want in [
    ("f_no_colon", b"F30", "N:D"),
    ("f_zero_den", b"F30:0", "N:D"),
    ("a_garbage", b"Ax:y", "N:D"),
    ("i_bad", b"Iz", "interlacing"),
    ("tag_unknown", b"Q1", "unknown header tag"),
]:
    add(f"{name}.y4m", b"YUV4MPEG2 W8 H6 " + t + b"\n" + body, "err", 0, want)
add("x_tags_kept.y4m", b"YUV4MPEG2 W8 H6 XYSCSS=420JPEG XFOO=bar XCOLORRANGE=FULL\n" + body, "ok", 1)

# -- FRAME markers and frame parameters. -------------------------------------
p0, p1 = picture(0, 8, 6), picture(1, 8, 6)
H8 = b"YUV4MPEG2 W8 H6 C420jpeg\n"
add("frame_marker_typo.y4m", H8 + b"FRAMX\n" + p0, "err", 0, "expected a FRAME marker")
add("frame_marker_lowercase.y4m", H8 + b"frame\n" + p0, "err", 0, "expected a FRAME marker")
add("frame_marker_glued.y4m", H8 + b"FRAMEX\n" + p0, "err", 0, "expected a FRAME marker")
add("frame_marker_missing.y4m", H8 + p0, "err", 0, "expected a FRAME marker")
add("frame_marker_blank_line.y4m", H8 + b"\n", "err", 0, "expected a FRAME marker")
add("frame_marker_no_newline_eof.y4m", H8 + b"FRAME", "err", 0, "frame 0 is truncated")
add("frame_marker_partial_eof.y4m", stream(H8, [p0]) + b"FRA", "err", 1, "frame 1 is truncated")
add("frame_second_marker_bad.y4m", stream(H8, [p0]) + b"FRAME_\n" + p1, "err", 1,
    "bad Y4M frame 1: expected a FRAME marker")
add("frame_params.y4m", H8 + b"FRAME Ip XFOO=1\n" + p0 + b"FRAME Ixyz\n" + p1, "ok", 2)
add("trailing_garbage.y4m", stream(H8, [p0, p1]) + b"garbage", "err", 2,
    "bad Y4M frame 2: expected a FRAME marker")
add("trailing_newline.y4m", stream(H8, [p0]) + b"\n", "err", 1,
    "bad Y4M frame 1: expected a FRAME marker")
# A second header where frame 1 should be: Y4M has no size change.
add("size_change_new_header.y4m",
    stream(H8, [p0]) + b"YUV4MPEG2 W10 H6 C420jpeg\n" + stream(b"", [picture(1, 10, 6)]),
    "err", 1, "bad Y4M frame 1: expected a FRAME marker")
# Frame 1 is 10x6 in an 8x6 stream: its first 72 bytes pass as a frame, and
# the misalignment shows at frame 2's marker. Y4M has no way to tell sooner.
add("size_change_bigger_frame.y4m",
    stream(H8, [p0, picture(1, 10, 6), picture(2, 10, 6)]), "err", 2,
    "bad Y4M frame 2: expected a FRAME marker")
# Frame 1 is 6x6: reading 72 bytes runs into frame 2, whose remaining bytes
# are then taken for frame 2's marker line.
add("size_change_smaller_frame.y4m",
    stream(H8, [p0, picture(1, 6, 6), picture(2, 6, 6)]), "err", 2,
    "bad Y4M frame 2: expected a FRAME marker")
add("frame_16bit_odd_bytes.y4m",
    stream(b"YUV4MPEG2 W4 H2 C420p10\n", [picture(0, 4, 2, "420", 10)])[:-1], "err", 0,
    "frame 0 is truncated")

# -- Tiny and empty streams (documented successes). --------------------------
add("size_1x1_420.y4m", stream(b"YUV4MPEG2 W1 H1 C420jpeg\n", [picture(0, 1, 1)]), "ok", 1)
add("size_1x1_444p16.y4m",
    stream(b"YUV4MPEG2 W1 H1 C444p16\n", [picture(0, 1, 1, "444", 16)] * 2), "ok", 2)
add("size_1x1_mono.y4m", stream(b"YUV4MPEG2 W1 H1 Cmono\n", [picture(0, 1, 1, "mono")]), "ok", 1)
add("size_2x1_420.y4m", stream(b"YUV4MPEG2 W2 H1 C420jpeg\n", [picture(0, 2, 1)] * 3), "ok", 3)
add("size_2x1_422p10.y4m",
    stream(b"YUV4MPEG2 W2 H1 C422p10\n", [picture(1, 2, 1, "422", 10)]), "ok", 1)
add("size_1x2_444.y4m", stream(b"YUV4MPEG2 W1 H2 C444\n", [picture(2, 1, 2, "444")]), "ok", 1)
# Found by the pipeline fuzzer: a 1-wide 4:2:0 or 4:2:2 frame at x4 or more
# panicked (chroma rows shorter than the factor). malformed.rs runs every
# "ok" file at -s 4 and -s 8 as well.
add("size_1x3_422.y4m", stream(b"YUV4MPEG2 W1 H3 C422\n", [picture(0, 1, 3, "422")]), "ok", 1)
add("size_3x5_420_odd.y4m", stream(b"YUV4MPEG2 W3 H5 C420jpeg\n", [picture(0, 3, 5)]), "ok", 1)
add("zero_frames.y4m", H8, "ok", 0)
add("zero_frames_8192x8192.y4m", b"YUV4MPEG2 W8192 H8192 C420jpeg\n", "ok", 0)
add("huge_frame_truncated.y4m", b"YUV4MPEG2 W8192 H8192 C420jpeg\nFRAME\n" + p0, "err", 0,
    "frame 0 is truncated")

for old in os.listdir(HERE):
    if old.endswith(".y4m"):
        os.remove(os.path.join(HERE, old))
for name, data in files.items():
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data)
with open(os.path.join(HERE, "expected.txt"), "w") as f:
    f.write("# Written by gen.py; checked by tests/malformed.rs.\n")
    f.write("# name\tok|err\tframes in the output\tpart of the error message\n")
    for name in sorted(files):
        kind, n, want = expect[name]
        f.write(f"{name}\t{kind}\t{n}" + (f"\t{want}" if kind == "err" else "") + "\n")
print(f"{len(files)} files, {sum(map(len, files.values()))} bytes")
