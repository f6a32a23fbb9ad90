"""Tiny dependency-free plotting for the benchmarks (no matplotlib here): a 3x5 pixel font,
lines, log-log panels and a PNG writer (zlib + struct), drawing into uint8 RGB arrays."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np

_FONT = {  # 3x5 glyphs, rows top-down
    "0": "111101101101111",
    "1": "010110010010111",
    "2": "111001111100111",
    "3": "111001111001111",
    "4": "101101111001001",
    "5": "111100111001111",
    "6": "111100111101111",
    "7": "111001001001001",
    "8": "111101111101111",
    "9": "111101111001111",
    "e": "000111111100111",
    ".": "000000000000010",
    "%": "101001010100101",
    "-": "000000111000000",
    " ": "000000000000000",
    "A": "010101111101101",
    "C": "111100100100111",
    "D": "110101101101110",
    "E": "111100111100111",
    "I": "111010010010111",
    "L": "100100100100111",
    "M": "101111111101101",
    "N": "110101101101101",
    "P": "111101111100100",
    "R": "110101110101101",
    "S": "111100111001111",
    "T": "111010010010010",
    "U": "101101101101111",
    "X": "101101010101101",
    "/": "001001010100100",
    "O": "111101101101111",
    "W": "101101111111101",
    "B": "110101110101110",
    "Z": "111001010100111",
    "G": "111100101101111",
    "H": "101101111101101",
    "K": "101101110101101",
    "F": "111100111100100",
    "Y": "101101010010010",
    "V": "101101101101010",
    "J": "001001001101111",
    "Q": "111101101111001",
    "=": "000111000111000",
    "(": "010100100100010",
    ")": "010001001001010",
    ":": "000010000010000",
    "+": "000010111010000",
    ",": "000000000010100",
    ">": "100010001010100",
    "<": "001010100010001",
}


def text(img, x, y, s, color, scale=2):
    for ch in s:
        g = _FONT.get(ch) or _FONT.get(ch.upper(), _FONT[" "])  # "e": the exponent glyph
        for k, bit in enumerate(g):
            if bit == "1":
                r, c = divmod(k, 3)
                img[y + r * scale : y + (r + 1) * scale, x + c * scale : x + (c + 1) * scale] = (
                    color
                )
        x += 4 * scale


def line(img, x0, y0, x1, y1, color, width=2):
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.linspace(x0, x1, n).round().astype(int)
    ys = np.linspace(y0, y1, n).round().astype(int)
    h, w = img.shape[:2]
    for dx in range(-(width // 2), width - width // 2):
        for dy in range(-(width // 2), width - width // 2):
            ok = (xs + dx >= 0) & (xs + dx < w) & (ys + dy >= 0) & (ys + dy < h)
            img[ys[ok] + dy, xs[ok] + dx] = color


def dashed(img, x0, y0, x1, y1, color, dash=8):
    n = max(1, int(math.hypot(x1 - x0, y1 - y0) // dash))
    for k in range(0, n, 2):
        a, b = k / n, min(1.0, (k + 1) / n)
        line(
            img,
            x0 + a * (x1 - x0),
            y0 + a * (y1 - y0),
            x0 + b * (x1 - x0),
            y0 + b * (y1 - y0),
            color,
            1,
        )


def panel(img, ox, oy, w, h, xs, series, ylabel, xlabel="LIGHTS N"):
    """Log-log panel at (ox, oy), size w x h. series: [(ys, color, dashed, label)]."""
    ink, grey = (0, 0, 0), (200, 200, 200)
    allx = np.asarray(xs, float)
    ally = np.concatenate([np.asarray(s[0], float) for s in series])
    ally = ally[ally > 0]
    x_lo, x_hi = math.floor(math.log10(allx.min())), math.ceil(math.log10(allx.max()))
    y_lo, y_hi = math.floor(math.log10(ally.min())), math.ceil(math.log10(ally.max()))
    if x_hi == x_lo:
        x_hi += 1
    if y_hi == y_lo:
        y_hi += 1
    L, R, T, B = 60, 10, 30, 40  # margins

    def px(x):
        return ox + L + (math.log10(x) - x_lo) / (x_hi - x_lo) * (w - L - R)

    def py(y):
        return oy + h - B - (math.log10(y) - y_lo) / (y_hi - y_lo) * (h - T - B)

    x0, x1, y0, y1 = ox + L, ox + w - R, oy + T, oy + h - B
    for e in range(x_lo, x_hi + 1):  # grid + ticks
        for m in range(1, 10):
            v = m * 10.0**e
            if v > 10.0**x_hi:
                break
            X = int(round(px(v)))
            if m == 1:
                img[y0:y1, X] = grey
                line(img, X, y1, X, y1 + 7, ink, 1)
                text(img, X - 12, y1 + 10, f"1e{e}", ink)
            else:
                line(img, X, y1, X, y1 + 3, ink, 1)
    for e in range(y_lo, y_hi + 1):
        for m in range(1, 10):
            v = m * 10.0**e
            if v > 10.0**y_hi:
                break
            Y = int(round(py(v)))
            if m == 1:
                img[Y, x0:x1] = grey
                line(img, x0 - 7, Y, x0, Y, ink, 1)
                lab = f"1e{e}"
                text(img, x0 - 10 - 8 * len(lab), Y - 5, lab, ink)
            else:
                line(img, x0 - 3, Y, x0, Y, ink, 1)
    line(img, x0, y1, x1, y1, ink, 1)
    line(img, x0, y0, x0, y1, ink, 1)
    line(img, x1, y0, x1, y1, ink, 1)
    line(img, x0, y0, x1, y0, ink, 1)
    text(img, x0, oy + 8, ylabel, ink)
    text(img, (x0 + x1) // 2 - 4 * len(xlabel), y1 + 24, xlabel, ink)
    ly = y0 + 8  # legend, top-left inside the panel
    for ys, color, is_dashed, label in series:
        pts = [(px(x), py(y)) for x, y in zip(xs, ys) if y > 0]
        for (a, b), (c, d) in zip(pts, pts[1:]):
            (globals()["dashed"] if is_dashed else line)(img, a, b, c, d, color)
        if not is_dashed:
            for a, b in pts:
                img[int(b) - 3 : int(b) + 4, int(a) - 3 : int(a) + 4] = color
        line(img, x0 + 8, ly + 4, x0 + 28, ly + 4, color, 1 if is_dashed else 2)
        text(img, x0 + 34, ly, label, color)
        ly += 16


def _axis(lo, hi, log):
    """(to_unit, ticks) of an axis over data range [lo, hi]: to_unit maps a value to [0, 1],
    ticks is [(value, label, major)]. Log: whole decades, minor ticks at 2..9. Linear: 1-2-5
    steps, about five labelled ticks."""
    if log:
        a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
        if b == a:
            b += 1
        ticks = [
            (m * 10.0**e, f"1e{e}" if m == 1 else "", m == 1)
            for e in range(a, b + 1)
            for m in range(1, 10)
            if m * 10.0**e <= 10.0**b
        ]
        return (lambda v: (math.log10(v) - a) / (b - a)), ticks
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / 5
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    a, b = math.floor(lo / step) * step, math.ceil(hi / step) * step
    ticks = [
        (a + k * step, f"{a + k * step:g}", True) for k in range(int(round((b - a) / step)) + 1)
    ]
    return (lambda v: (v - a) / (b - a)), ticks


def xy_panel(
    img, ox, oy, w, h, series, xlabel, ylabel, xlog=True, ylog=True, vlines=(), legend="tl"
):
    """Panel at (ox, oy), size w x h, each axis linear or log, each series with its own xs.
    series: [(xs, ys, color, dashed, label, point_labels or None)]; point_labels are drawn
    next to the points (small font). vlines: [(x, color, label)] dashed vertical markers.
    legend: "tl" (top left inside the panel) or "bl" (bottom left)."""
    ink, grey = (0, 0, 0), (200, 200, 200)
    allx = np.concatenate(
        [np.asarray(s[0], float) for s in series] + [np.array([v[0] for v in vlines], float)]
    )
    ally = np.concatenate([np.asarray(s[1], float) for s in series])
    allx = allx[np.isfinite(allx) & ((allx > 0) if xlog else True)]
    ally = ally[np.isfinite(ally) & ((ally > 0) if ylog else True)]
    if len(allx) == 0:
        allx = np.array([1.0, 10.0])
    if len(ally) == 0:
        ally = np.array([1.0, 10.0])
    fx, xt = _axis(allx.min(), allx.max(), xlog)
    fy, yt = _axis(ally.min(), ally.max(), ylog)
    L, R, T, B = 70, 10, 30, 40
    x0, x1, y0, y1 = ox + L, ox + w - R, oy + T, oy + h - B

    def px(x):
        return x0 + fx(x) * (x1 - x0)

    def py(y):
        return y1 - fy(y) * (y1 - y0)

    for v, lab, major in xt:
        X = int(round(px(v)))
        if major:
            img[y0:y1, X] = grey
        line(img, X, y1, X, y1 + (7 if major else 3), ink, 1)
        if lab:
            text(img, X - 2 * len(lab), y1 + 10, lab, ink)
    for v, lab, major in yt:
        Y = int(round(py(v)))
        if major:
            img[Y, x0:x1] = grey
        line(img, x0 - (7 if major else 3), Y, x0, Y, ink, 1)
        if lab:
            text(img, x0 - 10 - 8 * len(lab), Y - 5, lab, ink)
    for a, b, c, d in ((x0, y1, x1, y1), (x0, y0, x0, y1), (x1, y0, x1, y1), (x0, y0, x1, y0)):
        line(img, a, b, c, d, ink, 1)
    text(img, x0, oy + 8, ylabel, ink)
    text(img, (x0 + x1) // 2 - 4 * len(xlabel), y1 + 24, xlabel, ink)
    for k, (x, color, label) in enumerate(vlines):
        X = px(x)
        dashed(img, X, y0, X, y1, color)
        if label:
            text(img, int(X) - 4 * len(label) - 3, y0 + 4 + 9 * k, label, color, scale=1)
    ly = y0 + 8 if legend == "tl" else y1 - 8 - 16 * len(series)
    for xs, ys, color, is_dashed, label, plabels in series:
        keep = [
            k
            for k, (x, y) in enumerate(zip(xs, ys))
            if np.isfinite(x) and np.isfinite(y) and (x > 0 or not xlog) and (y > 0 or not ylog)
        ]
        pts = [(px(xs[k]), py(ys[k])) for k in keep]
        for (a, b), (c, d) in zip(pts, pts[1:]):
            (dashed if is_dashed else line)(img, a, b, c, d, color)
        for k, (a, b) in zip(keep, pts):
            img[max(0, int(b) - 3) : int(b) + 4, max(0, int(a) - 3) : int(a) + 4] = color
            if plabels is not None and plabels[k]:
                text(img, int(a) + 5, int(b) - 9, plabels[k], color, scale=1)
        line(img, x0 + 8, ly + 4, x0 + 28, ly + 4, color, 1 if is_dashed else 2)
        text(img, x0 + 34, ly, label, color)
        ly += 16


def write_png(path, rgb):
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[j].astype(np.uint8).tobytes() for j in range(h))

    def chunk(tag, data):
        c = tag + data
        return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)

    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw, 9))
        + chunk(b"IEND", b"")
    )
    with open(path, "wb") as f:
        f.write(png)


def tonemap(rgb):
    """Linear HDR (h, w, 3) -> uint8 display: x / (1 + x), then gamma 2.2."""
    x = np.clip(np.asarray(rgb, np.float64), 0, None)
    return (np.clip(x / (1 + x), 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
