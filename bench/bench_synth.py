"""Speed of ``gaitfit synth``: render time per camera-frame and synthesis time per trial frame.

Prints JSON. Default trial: 4 cameras × 640×480, normative mean gait, 60 frames (``--frames N``).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from gaitfit.synth.trial import SynthOptions, synthesize


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=60)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        synthesize(os.path.join(tmp, "warmup"), SynthOptions(frames=2, width=160, height=120))  # JIT compile
        compile_s = time.perf_counter() - t0
        result = synthesize(os.path.join(tmp, "trial"), SynthOptions(frames=args.frames, seed=1))
    t = result.timings_s
    n_cam, F = len(result.cameras), len(result.x)
    print(
        json.dumps(
            {
                "benchmark": "synth",
                "cameras": n_cam,
                "frames": F,
                "image": [result.cameras[0].width, result.cameras[0].height],
                "jit_warmup_s": compile_s,
                "render_ms_per_camera_frame": 1e3 * t["render_s"] / (n_cam * F),
                "render_camera_frames_per_s": n_cam * F / t["render_s"],
                "synth_s_per_trial_frame": t["total_s"] / F,
                "synth_total_s": t["total_s"],
                "stages_s": t,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
