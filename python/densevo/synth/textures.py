"""Procedural, band-limited surface textures defined in metres.

Every surface of the synthetic scene carries a texture image whose texels are
``TEXEL`` metres apart on the surface itself, so the pattern has a fixed size in
the world and shrinks or grows on screen with distance like real paint. The
images are built once per scene from a seeded generator and sampled bilinearly
by the renderer.

Band limit. Smooth content is cubic B-spline value noise whose finest lattice
spacing is ``FINEST_SPACING``; a cubic B-spline attenuates everything above the
lattice Nyquist frequency by more than 30 dB, so the shortest wavelength present
is about two lattice spacings (~3 cm). Viewed frontally at 4 m with fx = 525 px
that is ~4 px per period, i.e. 8 sub-samples per period with 2x2 supersampling,
well above Nyquist. Sharp patterns (posters, books, planks) are rasterised on the
texel grid and the whole image is then blurred with a binomial [1, 2, 1] / 4
kernel, which limits edges to a width of about two texels (~8 mm): edges look
like edges at 0.5 m and stay below one pixel at 4 m, where the 2x2 supersampling
anti-aliases them like object silhouettes.
"""

from __future__ import annotations

import numpy as np

#: Texel spacing on every surface, metres.
TEXEL = 0.004
#: Texels of padding around each face so that bilinear taps never leave the face.
MARGIN = 2
#: Finest value-noise lattice spacing, metres (shortest wavelength ~2x this).
FINEST_SPACING = 0.016
#: Texture styles of the scene: ``office`` (posters, books, planks, tiles: sharp edges and
#: strong gradients) and ``smooth`` (slowly varying paint only, see :func:`smooth_texture`).
TEXTURE_STYLES = ("office", "smooth")
#: Finest lattice spacing of :func:`smooth_texture`, metres (shortest wavelength ~8 cm).
SMOOTH_FINEST_SPACING = 0.04


def _bspline_weights(frac: np.ndarray) -> np.ndarray:
    """Uniform cubic B-spline weights for the 4 lattice points around ``frac``."""
    f = frac
    f2 = f * f
    f3 = f2 * f
    return np.stack(
        [
            (1.0 - f) ** 3,
            3.0 * f3 - 6.0 * f2 + 4.0,
            -3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0,
            f3,
        ],
        axis=1,
    ) / 6.0


def _bspline_taps(pos: np.ndarray, n_periodic: int | None = None):
    """Lattice indices (n, 4) and weights (n, 4) of B-spline interpolation at ``pos``.

    ``pos`` are sample positions in lattice units. With ``n_periodic`` the lattice
    wraps around (used for the seamless side of a cylinder). Returns the lattice
    size as a third value.
    """
    j = np.floor(pos).astype(np.int64)
    w = _bspline_weights(pos - j).astype(np.float32)
    if n_periodic is None:
        cols = (j - j.min())[:, None] + np.arange(4)
        n_lat = int(cols.max()) + 1
    else:
        cols = (j[:, None] - 1 + np.arange(4)) % n_periodic
        n_lat = n_periodic
    return cols, w, n_lat


def _unit_variance_scale() -> float:
    """1 / std of 2-D B-spline-interpolated unit white noise (averaged over phase)."""
    f = np.linspace(0.0, 1.0, 2001)
    e1 = float(np.mean(np.sum(_bspline_weights(f) ** 2, axis=1)))
    return 1.0 / e1  # 2-D: variance is e1**2, so std is e1


_NOISE_SCALE = _unit_variance_scale()


class TextureCanvas:
    """A texture image under construction, with metric texel coordinates.

    Texel ``(i, j)`` (column, row) sits at surface coordinates
    ``((i - MARGIN) * texel, (j - MARGIN) * texel)``; the canvas covers
    ``[0, width_m] x [0, height_m]`` plus ``MARGIN`` texels on every side. With
    ``periodic_x`` the x axis wraps with period ``width_m``: there is no x margin
    and the column count is chosen so the period is a whole number of texels
    (one extra wrap column is appended by :meth:`finish`).
    """

    def __init__(self, width_m: float, height_m: float, rng: np.random.Generator,
                 periodic_x: bool = False, texel: float = TEXEL):
        self.rng = rng
        self.periodic_x = periodic_x
        self.width_m = float(width_m)
        self.height_m = float(height_m)
        if periodic_x:
            self.nx = max(8, int(round(width_m / texel)))
            self.texel_x = self.width_m / self.nx
            self.xs = np.arange(self.nx) * self.texel_x
        else:
            self.nx = int(np.ceil(width_m / texel)) + 2 * MARGIN + 1
            self.texel_x = texel
            self.xs = (np.arange(self.nx) - MARGIN) * texel
        self.ny = int(np.ceil(height_m / texel)) + 2 * MARGIN + 1
        self.texel_y = texel
        self.ys = (np.arange(self.ny) - MARGIN) * texel
        self.img = np.zeros((self.ny, self.nx), np.float32)

    # -- smooth content -------------------------------------------------------

    def noise(self, spacing_x: float, spacing_y: float | None = None) -> np.ndarray:
        """Unit-variance cubic B-spline value noise with the given lattice spacing."""
        spacing_y = spacing_x if spacing_y is None else spacing_y
        rng = self.rng
        cy, wy, ny_lat = _bspline_taps(self.ys / spacing_y + rng.uniform(0.0, 1.0))
        if self.periodic_x:
            n_per = max(4, int(round(self.width_m / spacing_x)))
            cx, wx, nx_lat = _bspline_taps(self.xs / self.width_m * n_per + rng.uniform(0.0, 1.0), n_per)
        else:
            cx, wx, nx_lat = _bspline_taps(self.xs / spacing_x + rng.uniform(0.0, 1.0))
        lattice = rng.standard_normal((ny_lat, nx_lat)).astype(np.float32)
        # Separable interpolation with 4 taps per axis: O(8 N) instead of a dense product.
        rows = sum(lattice[:, cx[:, k]] * wx[:, k] for k in range(4))
        out = rows[cy[:, 0], :] * wy[:, 0, None]
        for k in range(1, 4):
            tap = rows[cy[:, k], :]
            tap *= wy[:, k, None]
            out += tap
        return out * np.float32(_NOISE_SCALE)

    def add_octaves(self, coarsest: float, finest: float, amplitude: float,
                    falloff: float = 0.75, anisotropy: float = 1.0) -> None:
        """Add a fractal sum of value-noise octaves (spacings halve each octave).

        ``falloff`` is the amplitude ratio between consecutive octaves; values
        near 1 keep fine detail (and strong gradients) prominent. ``anisotropy``
        stretches the x spacing (wood grain, brushed metal).
        """
        spacing, amp = coarsest, amplitude
        while spacing >= finest * 0.999:
            self.img += amp * self.noise(spacing * anisotropy, spacing)
            spacing *= 0.5
            amp *= falloff

    # -- sharp content (rasterised, blurred in finish()) ------------------------

    def _index_range(self, coords: np.ndarray, lo: float, hi: float) -> slice:
        i0 = int(np.searchsorted(coords, lo))
        i1 = int(np.searchsorted(coords, hi))
        return slice(i0, max(i0, i1))

    def rect(self, x0: float, y0: float, x1: float, y1: float, value: float,
             mode: str = "set") -> tuple[slice, slice]:
        """Fill (``set``) or offset (``add``) an axis-aligned rectangle in metres."""
        sy = self._index_range(self.ys, y0, y1)
        sx = self._index_range(self.xs, x0, x1)
        if mode == "set":
            self.img[sy, sx] = value
        else:
            self.img[sy, sx] += value
        return sy, sx

    def blend_rect(self, x0: float, y0: float, x1: float, y1: float,
                   content: np.ndarray | float, alpha: float = 1.0) -> None:
        """Blend ``content`` (full-canvas array or scalar) into a rectangle."""
        sy = self._index_range(self.ys, y0, y1)
        sx = self._index_range(self.xs, x0, x1)
        src = content[sy, sx] if isinstance(content, np.ndarray) else content
        self.img[sy, sx] = (1.0 - alpha) * self.img[sy, sx] + alpha * src

    def finish(self, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
        """Blur with [1,2,1]/4 (band limit), map percentiles to ``[lo, hi]``, return float32."""
        img = self.img
        if self.periodic_x:
            img = 0.25 * (np.roll(img, 1, axis=1) + 2.0 * img + np.roll(img, -1, axis=1))
        else:
            pad = np.pad(img, ((0, 0), (1, 1)), mode="edge")
            img = 0.25 * (pad[:, :-2] + 2.0 * pad[:, 1:-1] + pad[:, 2:])
        pad = np.pad(img, ((1, 1), (0, 0)), mode="edge")
        img = 0.25 * (pad[:-2] + 2.0 * pad[1:-1] + pad[2:])
        p_lo, p_hi = np.percentile(img[::3, ::3], [0.5, 99.5])
        img = (img - p_lo) / max(p_hi - p_lo, 1e-9)
        img = lo + (hi - lo) * np.clip(img, 0.0, 1.0)
        if self.periodic_x:
            img = np.concatenate([img, img[:, :1]], axis=1)
        out = np.ascontiguousarray(img, dtype=np.float32)
        out.flags.writeable = False
        return out


# ---------------------------------------------------------------------------
# Surface recipes. Each returns a float32 image in [0, 1] for the canvas size.
# ---------------------------------------------------------------------------


def _posters(c: TextureCanvas, count: int, max_size: float, bottom: float) -> None:
    """Framed pictures with high-contrast content: dense gradients and straight edges."""
    rng = c.rng
    w, h = c.width_m, c.height_m
    content = 0.9 * c.noise(0.12) + 0.6 * c.noise(0.05) + 0.35 * c.noise(0.025)
    placed: list[tuple[float, float, float, float]] = []
    for _ in range(count * 8):
        if len(placed) >= count:
            break
        pw = rng.uniform(0.25, max_size)
        ph = rng.uniform(0.25, max_size) * rng.choice([0.6, 1.0, 1.4])
        if pw > w - 0.2 or ph > h - bottom - 0.2:
            continue
        x0 = rng.uniform(0.1, w - pw - 0.1)
        y0 = rng.uniform(bottom, h - ph - 0.1)
        if any(x0 < q[2] + 0.06 and q[0] < x0 + pw + 0.06 and y0 < q[3] + 0.06 and q[1] < y0 + ph + 0.06
               for q in placed):
            continue
        placed.append((x0, y0, x0 + pw, y0 + ph))
        frame = rng.uniform(0.015, 0.04)
        c.rect(x0, y0, x0 + pw, y0 + ph, rng.choice([-1.2, 1.2]) + rng.uniform(-0.2, 0.2))
        sy = c._index_range(c.ys, y0 + frame, y0 + ph - frame)
        sx = c._index_range(c.xs, x0 + frame, x0 + pw - frame)
        style = rng.integers(3)
        if style == 0:  # photograph-like: smooth high-contrast noise
            c.img[sy, sx] = rng.uniform(-0.3, 0.3) + content[sy, sx]
        elif style == 1:  # chart-like: bars of random heights
            c.img[sy, sx] = rng.uniform(0.4, 0.9)
            nbar = int(rng.integers(3, 8))
            bw = (pw - 2 * frame) / nbar
            for k in range(nbar):
                top = y0 + frame + rng.uniform(0.2, 0.95) * (ph - 2 * frame)
                c.rect(x0 + frame + (k + 0.2) * bw, y0 + frame, x0 + frame + (k + 0.8) * bw, top,
                       rng.uniform(-1.0, -0.2))
        else:  # text-like: rows of dark blocks
            c.img[sy, sx] = 0.9
            line = rng.uniform(0.03, 0.05)
            y = y0 + frame + line
            while y + line < y0 + ph - frame:
                x = x0 + frame + 0.02
                while x < x0 + pw - frame - 0.04:
                    word = rng.uniform(0.03, 0.12)
                    c.rect(x, y, min(x + word, x0 + pw - frame - 0.02), y + 0.6 * line,
                           rng.uniform(-0.6, -0.2))
                    x += word + rng.uniform(0.02, 0.035)
                y += 1.8 * line


def _bookshelf(c: TextureCanvas, x0: float, width: float, y0: float, height: float) -> None:
    """Rows of books of random widths, heights and tones (many vertical edges)."""
    rng = c.rng
    shelf = 0.32
    c.rect(x0 - 0.03, y0 - 0.03, x0 + width + 0.03, y0 + height + 0.03, -1.0)
    y = y0
    while y + shelf <= y0 + height + 1e-6:
        x = x0
        while x < x0 + width - 0.03:
            bw = rng.uniform(0.022, 0.06)
            bh = rng.uniform(0.18, 0.29)
            tone = rng.uniform(-0.9, 1.2)
            c.rect(x, y + 0.02, min(x + bw, x0 + width), y + 0.02 + bh, tone)
            # a label band on some spines
            if rng.uniform() < 0.4:
                c.rect(x, y + 0.02 + 0.6 * bh, min(x + bw, x0 + width), y + 0.02 + 0.7 * bh, tone + 0.6)
            x += bw + rng.uniform(0.0, 0.006)
        c.rect(x0, y, x0 + width, y + 0.02, 0.8)
        y += shelf


def wall_texture(width_m: float, height_m: float, rng: np.random.Generator,
                 bookshelf: bool = False) -> np.ndarray:
    """Painted wall with posters, a skirting board and optionally a bookshelf."""
    c = TextureCanvas(width_m, height_m, rng)
    c.add_octaves(0.8, FINEST_SPACING, 0.45, falloff=0.85)
    if bookshelf:
        shelf_w = min(1.6, 0.45 * width_m)
        x0 = rng.uniform(0.2, width_m - shelf_w - 0.2)
        _bookshelf(c, x0, shelf_w, 0.35, min(1.9, height_m - 0.8))
        saved = c.img.copy()
        _posters(c, 4, 0.9, 0.6)
        sy = c._index_range(c.ys, 0.3, 0.35 + min(1.9, height_m - 0.8) + 0.05)
        sx = c._index_range(c.xs, x0 - 0.05, x0 + shelf_w + 0.05)
        c.img[sy, sx] = saved[sy, sx]
    else:
        _posters(c, int(rng.integers(5, 9)), 1.1, 0.5)
    c.rect(-1.0, -1.0, width_m + 1.0, 0.09, -0.9)  # skirting board
    c.rect(-1.0, 0.09, width_m + 1.0, 0.11, 0.5)
    return c.finish()


def floor_texture(width_m: float, height_m: float, rng: np.random.Generator) -> np.ndarray:
    """Wooden planks: per-plank tone, stretched grain noise and soft seams."""
    c = TextureCanvas(width_m, height_m, rng)
    plank_w = 0.19
    grain = 0.5 * c.noise(0.32, 0.024) + 0.35 * c.noise(0.16, 0.016)
    c.add_octaves(0.6, 0.03, 0.25, falloff=0.75)
    c.img += grain
    y = -plank_w * rng.uniform()
    while y < height_m + MARGIN * TEXEL:
        x = -rng.uniform(0.0, 1.4)
        while x < width_m + MARGIN * TEXEL:
            length = rng.uniform(0.8, 1.6)
            c.rect(x, y, x + length, y + plank_w, rng.uniform(-0.5, 0.5), mode="add")
            c.rect(x, y, x + 0.012, y + plank_w, -0.7, mode="add")  # butt joint
            x += length
        c.rect(-1.0, y, width_m + 1.0, y + 0.012, -0.8, mode="add")  # long seam
        y += plank_w
    return c.finish()


def ceiling_texture(width_m: float, height_m: float, rng: np.random.Generator) -> np.ndarray:
    """Suspended-ceiling tiles with metal grid and a few light panels."""
    c = TextureCanvas(width_m, height_m, rng)
    c.add_octaves(0.6, FINEST_SPACING, 0.25, falloff=0.85)
    tile = 0.6
    ox, oy = rng.uniform(0, tile), rng.uniform(0, tile)
    for k in range(-1, int(width_m / tile) + 2):
        x = ox + k * tile
        c.rect(x - 0.018, -1.0, x + 0.018, height_m + 1.0, -1.0)
    for k in range(-1, int(height_m / tile) + 2):
        y = oy + k * tile
        c.rect(-1.0, y - 0.018, width_m + 1.0, y + 0.018, -1.0)
    for _ in range(int(rng.integers(3, 6))):
        i = int(rng.integers(0, max(1, int(width_m / tile) - 1)))
        j = int(rng.integers(0, max(1, int(height_m / tile) - 2)))
        x0, y0 = ox + i * tile + 0.03, oy + j * tile + 0.03
        c.rect(x0, y0, x0 + tile - 0.06, y0 + 2 * tile - 0.06, 1.4)
        for s in range(1, 4):  # louvres
            xs = x0 + s * (tile - 0.06) / 4
            c.rect(xs - 0.012, y0, xs + 0.012, y0 + 2 * tile - 0.06, 0.6)
    return c.finish()


def object_texture(width_m: float, height_m: float, rng: np.random.Generator,
                   periodic_x: bool = False) -> np.ndarray:
    """Generic object surface: fractal noise plus labels or stripes."""
    c = TextureCanvas(width_m, height_m, rng, periodic_x=periodic_x)
    c.add_octaves(0.3, FINEST_SPACING, 0.4, falloff=0.9)
    style = rng.integers(3)
    if style == 0:  # stripes across the surface
        period = rng.uniform(0.06, 0.16)
        y = rng.uniform(0, period)
        while y < height_m:
            c.rect(-1.0, y, width_m + 1.0, y + period * rng.uniform(0.3, 0.6), rng.uniform(0.5, 1.1), mode="add")
            y += period
    elif style == 1:  # stickers / labels
        for _ in range(int(rng.integers(2, 6))):
            lw = rng.uniform(0.05, 0.5 * width_m + 0.05)
            lh = rng.uniform(0.04, 0.5 * height_m + 0.04)
            x0 = rng.uniform(0.0, max(width_m - lw, 0.01))
            y0 = rng.uniform(0.0, max(height_m - lh, 0.01))
            c.rect(x0, y0, x0 + lw, y0 + lh, rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 1.2), mode="add")
    else:  # blotches: thresholded noise gives organic edges
        blot = np.tanh(3.0 * c.noise(0.09))
        c.img += 0.6 * blot
    return c.finish()


def smooth_texture(width_m: float, height_m: float, rng: np.random.Generator,
                   periodic_x: bool = False) -> np.ndarray:
    """Slowly varying, edge-free paint: value-noise octaves of lattice spacing 0.8 m down to
    :data:`SMOOTH_FINEST_SPACING` (wavelengths 8 cm - 1.6 m), each octave 0.75 times as strong
    as the one before.

    In the default room (1.5-4 m away, fx = 525 px) the median intensity gradient is about
    0.005 per pixel and only about 2 % of the pixels (mostly object outlines) reach the
    fixed threshold 0.025 of ``AlignOptions.selection = "threshold"``, as on bare walls or
    furniture; the office textures have 16 % there.
    """
    c = TextureCanvas(width_m, height_m, rng, periodic_x=periodic_x)
    c.add_octaves(0.8, SMOOTH_FINEST_SPACING, 1.0, falloff=0.75)
    return c.finish()
