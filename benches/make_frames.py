"""Makes N calibration frame pairs from the shared pairs by shifting (edge-replicated) and
mirroring them: `python3 benches/make_frames.py SHARED_PAIRS OUT N`. Pure Python (PGM in, PGM
out), so the calibration benchmark of issue 15 needs nothing installed. Pair k is shared pair
k % 16, shifted by (dx, dy) in -6..6 x -4..4 and mirrored on every other round, the same shift
applied to both frames (the flow between them is unchanged)."""

import os
import sys


def read_pgm(path):
    with open(path, "rb") as f:
        data = f.read()
    fields, pos = [], 0
    while len(fields) < 4:
        while data[pos : pos + 1].isspace():
            pos += 1
        start = pos
        while not data[pos : pos + 1].isspace():
            pos += 1
        fields.append(data[start:pos])
    w, h = int(fields[1]), int(fields[2])
    pixels = data[pos + 1 : pos + 1 + w * h]
    return w, h, [pixels[r * w : (r + 1) * w] for r in range(h)]


def write_pgm(path, w, h, rows):
    with open(path, "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (w, h))
        for r in rows:
            f.write(r)


def shifted(w, h, rows, dx, dy, mirror):
    out = []
    for y in range(h):
        src = rows[min(max(y - dy, 0), h - 1)]
        if mirror:
            src = src[::-1]
        out.append(bytes(src[min(max(x - dx, 0), w - 1)] for x in range(w)))
    return out


def main():
    pairs, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    names = sorted(d for d in os.listdir(pairs) if os.path.isdir(os.path.join(pairs, d)))
    frames = {
        d: [read_pgm(os.path.join(pairs, d, f"frame{i}.pgm")) for i in (0, 1)] for d in names
    }
    for k in range(n):
        d = names[k % len(names)]
        round_ = k // len(names)
        dx, dy = round_ % 13 - 6, (round_ // 13) % 9 - 4
        mirror = round_ % 2 == 1
        target = os.path.join(out, f"{k:05d}")
        os.makedirs(target, exist_ok=True)
        for i, (w, h, rows) in enumerate(frames[d]):
            write_pgm(os.path.join(target, f"frame{i}.pgm"), w, h, shifted(w, h, rows, dx, dy, mirror))


if __name__ == "__main__":
    main()
