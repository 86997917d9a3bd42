#!/usr/bin/env python3
"""Render a Mitsuba 3 scene (e.g. one written by `kasumi export SCENE --mitsuba OUT.xml`) to an
OpenEXR image, deterministically: the same scene, seed and spp give the same image.

    python3 tools/mitsuba_render.py SCENE.xml OUT.exr [--spp N] [--seed S] [--variant scalar_rgb]

The image holds linear RGB radiance (float32, no alpha), one value per pixel: the box-filtered
average that kasumi's EXR output also holds. Prints one JSON line with the spp, seed, size and
the seconds spent rendering (not loading). Needs `pip install mitsuba==3.9.1`; on machines whose
LLVM cannot JIT Mitsuba's vectorised variants, only `scalar_rgb` runs (it uses every core).
"""

import argparse
import json
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="Mitsuba 3 scene file (.xml)")
    ap.add_argument("out", help="output OpenEXR file")
    ap.add_argument("--spp", type=int, default=0, help="samples per pixel (0: the scene's sampler)")
    ap.add_argument("--seed", type=int, default=0, help="sampler seed")
    ap.add_argument("--variant", default="scalar_rgb", help="Mitsuba variant (default scalar_rgb)")
    args = ap.parse_args()
    if args.spp < 0 or args.seed < 0:
        print("error: --spp and --seed must be >= 0", file=sys.stderr)
        return 2
    try:
        import mitsuba as mi
    except ImportError as e:
        print(f"error: cannot import mitsuba ({e}); install it with: python3 -m pip install mitsuba==3.9.1",
              file=sys.stderr)
        return 3
    try:
        mi.set_variant(args.variant)
    except Exception as e:  # Mitsuba raises a plain exception for an unavailable variant.
        print(f"error: Mitsuba variant {args.variant!r} is not available: {e}", file=sys.stderr)
        return 3
    try:
        scene = mi.load_file(args.scene)
    except Exception as e:
        print(f"error: {args.scene}: Mitsuba could not load the scene: {e}", file=sys.stderr)
        return 1
    start = time.perf_counter()
    image = mi.render(scene, seed=args.seed, spp=args.spp)
    seconds = time.perf_counter() - start
    # Asynchronous writes can leave a truncated file behind when the interpreter exits.
    mi.util.write_bitmap(args.out, image, write_async=False)
    film = scene.sensors()[0].film()
    size = film.crop_size()
    print(json.dumps({
        "scene": args.scene,
        "out": args.out,
        "variant": args.variant,
        "mitsuba": mi.__version__,
        "spp": args.spp if args.spp else scene.sensors()[0].sampler().sample_count(),
        "seed": args.seed,
        "width": int(size[0]),
        "height": int(size[1]),
        "seconds": round(seconds, 3),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
