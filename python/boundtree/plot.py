"""Line plots as PNG with NumPy only (no matplotlib): axes, ticks, labels, legend.

    from boundtree.plot import line_plot
    line_plot("fig8.png", [("build ms", tris, ms)], "triangles", "ms", "Build time",
              series2=[("Mpeak MB", tris, mb)], ylabel2="MB")

Text uses a built-in 5x7 bitmap font (digits, letters, a few symbols; lower case is drawn as
upper case).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import Error
from .png import check_writable, write_png

# 5x7 glyphs: 7 rows of 5 bits, most significant bit on the left.
_GLYPHS = {
    "0": "01110 10001 10011 10101 11001 10001 01110", "1": "00100 01100 00100 00100 00100 00100 01110",
    "2": "01110 10001 00001 00010 00100 01000 11111", "3": "11110 00001 00001 01110 00001 00001 11110",
    "4": "00010 00110 01010 10010 11111 00010 00010", "5": "11111 10000 11110 00001 00001 10001 01110",
    "6": "00110 01000 10000 11110 10001 10001 01110", "7": "11111 00001 00010 00100 01000 01000 01000",
    "8": "01110 10001 10001 01110 10001 10001 01110", "9": "01110 10001 10001 01111 00001 00010 01100",
    "A": "01110 10001 10001 11111 10001 10001 10001", "B": "11110 10001 10001 11110 10001 10001 11110",
    "C": "01110 10001 10000 10000 10000 10001 01110", "D": "11100 10010 10001 10001 10001 10010 11100",
    "E": "11111 10000 10000 11110 10000 10000 11111", "F": "11111 10000 10000 11110 10000 10000 10000",
    "G": "01110 10001 10000 10111 10001 10001 01111", "H": "10001 10001 10001 11111 10001 10001 10001",
    "I": "01110 00100 00100 00100 00100 00100 01110", "J": "00111 00010 00010 00010 00010 10010 01100",
    "K": "10001 10010 10100 11000 10100 10010 10001", "L": "10000 10000 10000 10000 10000 10000 11111",
    "M": "10001 11011 10101 10101 10001 10001 10001", "N": "10001 10001 11001 10101 10011 10001 10001",
    "O": "01110 10001 10001 10001 10001 10001 01110", "P": "11110 10001 10001 11110 10000 10000 10000",
    "Q": "01110 10001 10001 10001 10101 10010 01101", "R": "11110 10001 10001 11110 10100 10010 10001",
    "S": "01111 10000 10000 01110 00001 00001 11110", "T": "11111 00100 00100 00100 00100 00100 00100",
    "U": "10001 10001 10001 10001 10001 10001 01110", "V": "10001 10001 10001 10001 10001 01010 00100",
    "W": "10001 10001 10001 10101 10101 10101 01010", "X": "10001 10001 01010 00100 01010 10001 10001",
    "Y": "10001 10001 10001 01010 00100 00100 00100", "Z": "11111 00001 00010 00100 01000 10000 11111",
    " ": "00000 00000 00000 00000 00000 00000 00000", ".": "00000 00000 00000 00000 00000 01100 01100",
    ",": "00000 00000 00000 00000 01100 00100 01000", ":": "00000 01100 01100 00000 01100 01100 00000",
    "-": "00000 00000 00000 11111 00000 00000 00000", "+": "00000 00100 00100 11111 00100 00100 00000",
    "=": "00000 00000 11111 00000 11111 00000 00000", "/": "00001 00010 00010 00100 01000 01000 10000",
    "(": "00010 00100 01000 01000 01000 00100 00010", ")": "01000 00100 00010 00010 00010 00100 01000",
    "%": "11000 11001 00010 00100 01000 10011 00011", "_": "00000 00000 00000 00000 00000 00000 11111",
    "x": "00000 00000 10001 01010 00100 01010 10001", "*": "00000 10101 01110 11111 01110 10101 00000",
    "[": "01110 01000 01000 01000 01000 01000 01110", "]": "01110 00010 00010 00010 00010 00010 01110",
    "'": "00100 00100 01000 00000 00000 00000 00000", "#": "01010 01010 11111 01010 11111 01010 01010",
    "<": "00010 00100 01000 10000 01000 00100 00010", ">": "01000 00100 00010 00001 00010 00100 01000",
    "?": "01110 10001 00001 00010 00100 00000 00100", "!": "00100 00100 00100 00100 00100 00000 00100",
}
_FONT = {ch: np.array([[c == "1" for c in row] for row in rows.split()], bool) for ch, rows in _GLYPHS.items()}

PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189), (23, 190, 207),
           (140, 86, 75), (227, 119, 194)]


def text_bitmap(text: str, scale: int = 1) -> np.ndarray:
    """A boolean bitmap (7*scale rows) of `text` in the 5x7 font, one column between glyphs."""
    cols = []
    for ch in str(text):
        g = _FONT.get(ch, _FONT.get(ch.upper(), _FONT["?"]))
        cols.append(g)
        cols.append(np.zeros((7, 1), bool))
    bm = np.concatenate(cols[:-1], axis=1) if cols else np.zeros((7, 0), bool)
    return np.kron(bm, np.ones((scale, scale), bool)) if scale > 1 else bm


class Canvas:
    """An RGB8 raster with the few drawing operations a line plot needs."""

    def __init__(self, width: int, height: int, color=(255, 255, 255)):
        self.img = np.empty((height, width, 3), np.uint8)
        self.img[:] = color
        self.h, self.w = height, width

    def blit(self, bitmap: np.ndarray, x: int, y: int, color=(0, 0, 0)):
        h, w = bitmap.shape
        x0, y0, x1, y1 = max(0, x), max(0, y), min(self.w, x + w), min(self.h, y + h)
        if x0 >= x1 or y0 >= y1:
            return
        sub = bitmap[y0 - y:y1 - y, x0 - x:x1 - x]
        self.img[y0:y1, x0:x1][sub] = color

    def text(self, s: str, x: int, y: int, color=(0, 0, 0), scale=1, anchor="left", vertical=False):
        bm = text_bitmap(s, scale)
        if vertical:
            bm = np.rot90(bm)
        h, w = bm.shape
        if anchor == "center":
            x -= w // 2
        elif anchor == "right":
            x -= w
        elif anchor == "middle":  # centre both ways
            x -= w // 2
            y -= h // 2
        self.blit(bm, x, y, color)

    def rect(self, x0, y0, x1, y1, color):
        x0, x1 = sorted((int(x0), int(x1)))
        y0, y1 = sorted((int(y0), int(y1)))
        self.img[max(0, y0):min(self.h, y1 + 1), max(0, x0):min(self.w, x1 + 1)] = color

    def line(self, x0, y0, x1, y1, color, width=2):
        n = int(max(abs(x1 - x0), abs(y1 - y0)) * 2) + 2
        xs = np.linspace(x0, x1, n)
        ys = np.linspace(y0, y1, n)
        r = width / 2.0
        for dx in np.arange(-r + 0.5, r, 1.0):
            for dy in np.arange(-r + 0.5, r, 1.0):
                xi = np.round(xs + dx).astype(int)
                yi = np.round(ys + dy).astype(int)
                ok = (xi >= 0) & (xi < self.w) & (yi >= 0) & (yi < self.h)
                self.img[yi[ok], xi[ok]] = color


def nice_ticks(lo: float, hi: float, count: int = 5):
    """Round tick values covering [lo, hi] (1, 2, 5 times a power of ten)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [0.0, 1.0]
    if hi <= lo:
        hi = lo + (abs(lo) if lo else 1.0)
    raw = (hi - lo) / max(1, count)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    start = math.floor(lo / step) * step
    ticks, v = [], start
    while v <= hi + step * 1e-9:
        ticks.append(round(v, 12))
        v += step
    if ticks[-1] < hi:
        ticks.append(round(v, 12))
    return ticks


def format_tick(v: float) -> str:
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1e9:
        return f"{v / 1e9:g}G"
    if a >= 1e6:
        return f"{v / 1e6:g}M"
    if a >= 1e4:
        return f"{v / 1e3:g}k"
    if a >= 1:
        return f"{v:g}"
    return f"{v:.3g}"


def _panel(cv: Canvas, box, series, xlabel, ylabel, title, xr, show_x_labels=True):
    left, top, right, bottom = box
    ys_all = np.concatenate([np.asarray(s[2], float) for s in series]) if series else np.zeros(1)
    ys_all = ys_all[np.isfinite(ys_all)]
    ylo = min(0.0, float(ys_all.min())) if ys_all.size else 0.0
    yhi = float(ys_all.max()) if ys_all.size else 1.0
    yt = nice_ticks(ylo, yhi)
    xt = nice_ticks(*xr)
    x_lo, x_hi, y_lo, y_hi = xt[0], xt[-1], yt[0], yt[-1]

    def px(x):
        return left + (x - x_lo) / (x_hi - x_lo) * (right - left)

    def py(y):
        return bottom - (y - y_lo) / (y_hi - y_lo) * (bottom - top)

    grid, axis = (228, 228, 228), (40, 40, 40)
    for t in yt:
        cv.rect(left, py(t), right, py(t), grid)
        cv.text(format_tick(t), left - 6, int(py(t)) - 3, axis, anchor="right")
    for t in xt:
        cv.rect(px(t), top, px(t), bottom, grid)
        cv.rect(px(t), bottom, px(t), bottom + 4, axis)
        if show_x_labels:
            cv.text(format_tick(t), int(px(t)), bottom + 8, axis, anchor="center")
    cv.rect(left, top, left, bottom, axis)
    cv.rect(left, bottom, right, bottom, axis)
    cv.rect(left, top, right, top, axis)
    cv.rect(right, top, right, bottom, axis)
    if title:
        cv.text(title, (left + right) // 2, top - 22, (0, 0, 0), scale=2, anchor="center")
    if ylabel:
        cv.text(ylabel, left - 58, (top + bottom) // 2, axis, scale=2, anchor="middle", vertical=True)
    if xlabel and show_x_labels:
        cv.text(xlabel, (left + right) // 2, bottom + 24, axis, scale=2, anchor="center")
    for k, (label, xs, ys) in enumerate(series):
        color = PALETTE[k % len(PALETTE)]
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        pts = [(px(x), py(y)) for x, y in zip(xs, ys) if math.isfinite(x) and math.isfinite(y)]
        for (a, b), (c, d) in zip(pts, pts[1:]):
            cv.line(a, b, c, d, color, width=2)
        for a, b in pts:
            cv.rect(a - 2, b - 2, a + 2, b + 2, color)
        # Legend, top left inside the panel.
        ly = top + 10 + 14 * k
        cv.rect(left + 10, ly + 3, left + 28, ly + 4, color)
        cv.text(str(label), left + 34, ly, (0, 0, 0))


def line_plot(path, series, xlabel="", ylabel="", title="", series2=None, ylabel2=None, width=900, height=None):
    """Draws `series` (a list of (label, xs, ys)) as lines with markers and writes a PNG.

    With `series2` a second panel (its own y axis, `ylabel2`) is drawn below the first,
    sharing the x axis: e.g. build time above, peak memory below. Returns the path.
    """
    path = check_writable(path)
    panels = [(series, ylabel)] + ([(series2, ylabel2 or "")] if series2 else [])
    for s, _ in panels:
        for item in s:
            if len(item) != 3 or len(item[1]) != len(item[2]):
                raise Error("each series must be (label, xs, ys) with as many xs as ys")
    ph = 320
    height = height or (70 + len(panels) * (ph + 40) + 40)
    cv = Canvas(width, height)
    xs_all = np.concatenate([np.asarray(x, float) for s, _ in panels for _, x, _ in s] or [np.zeros(1)])
    xs_all = xs_all[np.isfinite(xs_all)]
    xr = (float(xs_all.min()), float(xs_all.max())) if xs_all.size else (0.0, 1.0)
    left, right = 90, width - 30
    panel_h = (height - 70 - 50 - 40 * (len(panels) - 1)) // len(panels)
    top = 50
    for k, (s, yl) in enumerate(panels):
        last = k == len(panels) - 1
        _panel(cv, (left, top, right, top + panel_h), s, xlabel, yl, title if k == 0 else "", xr, show_x_labels=last)
        top += panel_h + 40
    write_png(path, cv.img)
    return path


def timeline_png(path, events, title="", width=1000):
    """Draws an out-of-core build's timeline (Bvh.timeline(): dicts with what, start_ms,
    end_ms) as five lanes of bars against milliseconds: PHASE 1, BUILD (the build thread;
    serial batches draw there whole), and NODES OUT, UPLOAD, IDS OUT (the transfer threads:
    one for downloads, one for uploads where the GPU's second staging can be had).
    Transfer bars over the same milliseconds as a build bar are the overlap. Returns the path."""
    path = check_writable(path)
    lanes = [("PHASE 1", ("phase1",)), ("BUILD", ("build", "build (rolled back)", "upload, build, download")),
             ("NODES OUT", ("download nodes",)), ("UPLOAD", ("upload",)), ("IDS OUT", ("download ids",))]
    colors = {"phase1": PALETTE[4], "build": PALETTE[0], "build (rolled back)": PALETTE[1],
              "upload, build, download": PALETTE[0], "download nodes": PALETTE[3], "upload": PALETTE[2],
              "download ids": PALETTE[5]}
    ev = [e for e in events if e.get("end_ms", 0) >= e.get("start_ms", 0)]
    if not ev:
        raise Error("the timeline is empty (in-core builds have none)")
    lane_h, left, right, top = 34, 120, width - 30, 50
    height = top + lane_h * len(lanes) + 70
    cv = Canvas(width, height)
    t_hi = max(e["end_ms"] for e in ev)
    xt = nice_ticks(0.0, t_hi)

    def px(x):
        return left + x / xt[-1] * (right - left)

    bottom = top + lane_h * len(lanes)
    axis = (40, 40, 40)
    for t in xt:
        cv.rect(px(t), top, px(t), bottom, (228, 228, 228))
        cv.text(format_tick(t), int(px(t)), bottom + 8, axis, anchor="center")
    for k, (name, kinds) in enumerate(lanes):
        y0 = top + k * lane_h
        cv.text(name, left - 8, y0 + lane_h // 2 - 3, axis, anchor="right")
        for e in ev:
            if e["what"] in kinds:
                x0, x1 = px(e["start_ms"]), max(px(e["end_ms"]), px(e["start_ms"]) + 1)
                c = colors[e["what"]]
                if e.get("batch", -1) >= 0 and e["batch"] % 2:  # alternate shades: neighbouring batches stay apart
                    c = tuple(int(v + (255 - v) * 0.45) for v in c)
                cv.rect(x0, y0 + 6, x1, y0 + lane_h - 6, c)
    cv.rect(left, top, left, bottom, axis)
    cv.rect(left, bottom, right, bottom, axis)
    cv.text("MS SINCE THE BUILD STARTED", (left + right) // 2, bottom + 26, axis, scale=2, anchor="center")
    if title:
        cv.text(title, (left + right) // 2, top - 30, (0, 0, 0), scale=2, anchor="center")
    write_png(path, cv.img)
    return path
