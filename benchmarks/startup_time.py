"""How long a trained run takes to open: nerfstudio's ``eval_setup`` (what ns-eval / ns-export / ns-viewer pay
before they render), ``ns-export pointcloud`` end to end, and ``ns-viewer`` until its port listens.

    python -m benchmarks.startup_time outputs/scene/tomato-nerf-fast/*/config.yml [--label after] [--repeats 2]

Appends one row per run to benchmarks/results/startup.jsonl (with the load average: run it on a quiet machine,
and compare code versions in the same session, alternating them). To time an older checkout, run this file from
the current tree with ``PYTHONPATH=OLD_CHECKOUT``: the package imported is the old one.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict

RESULTS = Path(__file__).parent / "results" / "startup.jsonl"
BIN = Path(sys.executable).parent


def eval_setup_seconds(config: Path, test_mode: str) -> float:
    """Seconds of ``eval_setup(config, test_mode)`` in a fresh interpreter (imports not counted)."""
    code = (
        "import sys, time; import tomato_nerf.method_configs; from nerfstudio.utils.eval_utils import eval_setup; "
        f"t = time.perf_counter(); eval_setup(__import__('pathlib').Path(sys.argv[1]), test_mode={test_mode!r}); "
        "print('SECONDS', time.perf_counter() - t)"
    )
    done = subprocess.run([sys.executable, "-c", code, str(config)], capture_output=True, text=True, check=True)
    return float(next(line.split()[1] for line in done.stdout.splitlines() if line.startswith("SECONDS")))


def export_seconds(config: Path) -> float:
    """Wall time of ``ns-export pointcloud`` (1000 points, open3d normals) on ``config``."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run(
            [str(BIN / "ns-export"), "pointcloud", "--load-config", str(config), "--output-dir", out,
             "--num-points", "1000", "--normal-method", "open3d", "--save-world-frame", "True"],
            capture_output=True, check=True,
        )
        return time.perf_counter() - start


def viewer_seconds(config: Path, limit_s: float = 300.0) -> float:
    """Seconds from starting ``ns-viewer`` (loopback, a free port) until its websocket port accepts a connection."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    start = time.perf_counter()
    viewer = subprocess.Popen(
        [str(BIN / "ns-viewer"), "--load-config", str(config), "--viewer.websocket-host", "127.0.0.1",
         "--viewer.websocket-port", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        while time.perf_counter() - start < limit_s:
            with socket.socket() as client:
                if client.connect_ex(("127.0.0.1", port)) == 0:
                    return time.perf_counter() - start
            if viewer.poll() is not None:
                raise RuntimeError(f"ns-viewer exited with {viewer.returncode} before listening")
            time.sleep(0.2)
        raise TimeoutError(f"ns-viewer did not listen within {limit_s:.0f} s")
    finally:
        viewer.terminate()
        viewer.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", type=Path)
    parser.add_argument("--label", default="", help="e.g. the code version, stored with the row")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()
    import tomato_nerf

    for _ in range(args.repeats):
        row: Dict[str, object] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "label": args.label,
            "package": str(Path(tomato_nerf.__file__).parent),
            "config": str(args.config),
            "load_average_at_start": os.getloadavg()[0],
            "eval_setup_test_s": eval_setup_seconds(args.config, "test"),
            "eval_setup_inference_s": eval_setup_seconds(args.config, "inference"),
            "ns_export_pointcloud_s": export_seconds(args.config),
            "ns_viewer_listen_s": viewer_seconds(args.config),
        }
        args.output.parent.mkdir(parents=True, exist_ok=True)
        with open(args.output, "a") as out:
            out.write(json.dumps(row) + "\n")
        print(json.dumps(row))


if __name__ == "__main__":
    main()
