"""The README's picture: the demo's panorama (as the stitcher wrote it: composed from the
registered frames and turned level by the filter's panorama-to-world rotation; rolled by
the best yaw shift, since the heading is relative) above the simulated world it shows,
both equirectangular, with a label each.

Usage (``make picture``, after ``make demo``):
``.venv/bin/python tools/demo_picture.py PANORAMA.png TEXTURE.png OUT.png``.
"""
from __future__ import annotations

import sys

import cv2
import numpy as np

WIDTH = 640


def _read(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise SystemExit(f"demo_picture: cannot read {path} (run `make demo` first)")
    return img


def _panel(img: np.ndarray, label: str) -> np.ndarray:
    img = cv2.resize(img, (WIDTH, WIDTH // 2), interpolation=cv2.INTER_AREA)
    bar = np.full((22, WIDTH, 3), 255, np.uint8)
    cv2.putText(bar, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.vstack([bar, img])


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__)
        return 2
    from ukf_orientation.core.panorama.image_metrics import best_yaw_shift, resize_texture

    pano, texture = _read(argv[0]), _read(argv[1])
    out = argv[2]
    h, w = pano.shape[:2]
    shift, _ = best_yaw_shift(pano, resize_texture(texture, w, h))
    picture = np.vstack([_panel(np.roll(pano, shift, axis=1),
                                "the demo's panorama (player -> ukf -> stitcher), level; "
                                "heading aligned"),
                         _panel(texture, "the simulated world it shows")])
    if not cv2.imwrite(out, picture, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise SystemExit(f"demo_picture: cannot write {out}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
