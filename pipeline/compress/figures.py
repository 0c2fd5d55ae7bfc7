"""Report figures of the compression stage: difference images, histograms and rate-distortion curves."""

from __future__ import annotations

import numpy as np

from .. import report as rep


def difference_figure(reference: np.ndarray, settings: list[tuple[str, float | None]], max_rows: int = 6) -> bytes:
    """For one frame: |difference| on a fixed and a per-image scale, signed difference, histogram.

    ``reference`` is the lossless frame (cut to the pixels that were sent), ``settings`` the (codec,
    level) pairs to apply to it, the first ``max_rows`` drawn. The difference is taken against the
    lossless frame (greyscale L2 = absolute difference for one channel, as in the thesis); histograms
    leave out the zero bin and state the altered-pixel count.
    """
    from .codecs import get_codec

    rows = []
    for codec_name, level in settings[:max_rows]:
        codec = get_codec(codec_name)
        decoded = codec.decode(codec.encode(reference, level), reference.shape, reference.dtype)
        rows.append((f"{codec_name} @ {level if level is not None else 'default'}",
                     decoded.astype(np.int64) - reference.astype(np.int64)))
    fixed = max(1, max(int(np.abs(d).max()) for _, d in rows))
    fig = rep.new_figure(11.0, 2.3 * len(rows))
    for i, (label, diff) in enumerate(rows):
        absd = np.abs(diff)
        altered = int(np.count_nonzero(diff))
        panels = [(absd, 0, fixed, "magma", f"{label}: |diff|, fixed scale 0-{fixed}"),
                  (absd, 0, max(1, int(absd.max())), "magma", f"|diff|, own scale 0-{int(absd.max())}"),
                  (diff, -max(1, int(absd.max())), max(1, int(absd.max())), "RdBu_r", "signed diff")]
        for j, (img, lo, hi, cmap, title) in enumerate(panels):
            ax = fig.add_subplot(len(rows), 4, 4 * i + j + 1)
            im = ax.imshow(img, cmap=cmap, vmin=lo, vmax=hi)
            ax.set_title(title, fontsize=7)
            ax.axis("off")
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        ax = fig.add_subplot(len(rows), 4, 4 * i + 4)
        nonzero = diff[diff != 0]
        if nonzero.size:
            ax.hist(nonzero, bins=min(101, 2 * int(absd.max()) + 1), color="#444")
            rep.log_axis(ax, "y")
        ax.set_title(f"histogram without 0: {altered} altered ({100 * altered / diff.size:.2f} %)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    return rep.figure_png(fig)


def rd_figure(r: dict) -> bytes | None:
    """PSNR and SSIM against bits per pixel, one line per codec, the chosen setting marked (``r``: the
    compress stage's result)."""
    points = [p for p in r["rd"]]
    if not points:
        return None
    fig = rep.new_figure(9.0, 3.2)
    for k, (key, label) in enumerate((("psnr_db", "PSNR [dB]"), ("ssim", "SSIM")), start=1):
        ax = fig.add_subplot(1, 2, k)
        for codec in sorted({p["codec"] for p in points}):
            pts = sorted((p for p in points if p["codec"] == codec and p[key] is not None), key=lambda p: p["bpp"])
            ax.plot([p["bpp"] for p in pts], [p[key] for p in pts], "o-", ms=4, label=codec)
        mine = r["psnr_db_mean"] if key == "psnr_db" else r["ssim_mean"]
        if mine is not None:
            ax.plot([r["bpp"]], [mine], "k*", ms=10, label=f"sent: {r['codec']}")
        rep.log_axis(ax, "x")
        ax.set_xlabel("bits per pixel")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return rep.figure_png(fig)
