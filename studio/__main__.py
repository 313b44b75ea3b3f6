"""``wastseg-studio``: open recordings in the browser, see every layer, tune parameters live.

::

    wastseg-studio [REC.mcap ...] [--background BG.mcap|MODEL.npz|plane] [--gt DATASET]
                   [--params P.toml | --preset paper] [--workdir DIR] [--annotate DIR]
                   [--host 127.0.0.1] [--port 8080]

With no recording it opens the bundled ``recordings/demo.mcap``. Bad input is one line on
stderr and exit status 2, never a traceback. Binding to anything but a loopback address
prints a warning: studio has no authentication.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import studio
from studio.sources import Source, StudioError, Workdir
from wastseg.background import GmmModel
from wastseg.errors import WastsegError
from wastseg.io import open_recording
from wastseg.io.dataset import Dataset, read_dataset
from wastseg.params import PRESETS, Params

#: The recording opened when none is given.
DEMO = Path(studio.__file__).resolve().parents[1] / "recordings" / "demo.mcap"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="wastseg-studio",
        description="Open RGB-D recordings in the browser: every pipeline layer on the point "
        "cloud and the image, parameters tuned live.",
    )
    p.add_argument("recordings", nargs="*", metavar="REC.mcap", help=f"default: {DEMO.name}")
    p.add_argument(
        "--background",
        metavar="BG",
        help="empty-belt recording (.mcap), a saved model (.npz), or 'plane'; default: the "
        "first recording's belt-only frames (else a plane)",
    )
    p.add_argument("--gt", metavar="DATASET", help="ground-truth dataset folder of a recording")
    p.add_argument("--params", metavar="P.toml", help="parameter preset (TOML)")
    p.add_argument("--preset", choices=tuple(PRESETS), help="named preset instead of --params")
    p.add_argument(
        "--workdir",
        metavar="DIR",
        default=".",
        help="the only folder studio writes to (presets/, models/); default: here",
    )
    p.add_argument(
        "--annotate",
        metavar="DIR",
        help="annotation session folder (journal, exported datasets); default: "
        "<workdir>/annotations",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default loopback)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    return p


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _params(args: argparse.Namespace) -> Params:
    if args.params and args.preset:
        raise StudioError("give either --params or --preset, not both")
    if args.params:
        return Params.load(args.params)
    return Params.preset(args.preset or "default")


def _dataset(path: str | None, sources: list[Source]) -> None:
    """Attach ``--gt`` to the recording it belongs to (by file name, else the only one)."""
    if path is None:
        return
    ds: Dataset = read_dataset(path)
    target = sources[0] if len(sources) == 1 else None
    if ds.source is not None:
        for s in sources:
            if Path(ds.source.path).name == s.name:
                target = s
    if target is None:
        raise StudioError(f"{path}: its source recording is none of the ones opened")
    target.dataset = ds


def configure(args: argparse.Namespace) -> dict[str, Any]:
    """Open everything the arguments name; return the keyword arguments of StudioConfig.

    Raises
    ------
    WastsegError
        For a file that cannot be read, a mismatched model, a bad option combination.
    """
    params = _params(args)
    workdir = Workdir(args.workdir)
    paths = args.recordings or [str(DEMO)]
    sources = [Source(open_recording(p)) for p in paths]
    _dataset(args.gt, sources)
    first = sources[0]
    shape = first.rec.intrinsics.shape
    cfg: dict[str, Any] = {"sources": sources, "workdir": workdir}
    if args.annotate:
        cfg["annotate"] = Path(args.annotate)
    bg = args.background
    if bg == "plane" or (bg is None and params.background.mode == "plane"):
        params = params.replace("background.mode", "plane")
        cfg.update(model_source="plane")
    elif bg is not None and bg.endswith(".npz"):
        model = GmmModel.load(bg)
        if model.shape != shape:
            raise StudioError(
                f"{bg}: model is {model.shape[1]}x{model.shape[0]} but {first.name} is "
                f"{shape[1]}x{shape[0]}"
            )
        cfg.update(model=model, model_source=bg)
    elif bg is not None:
        src = Source(open_recording(bg))
        idx = src.rec.belt_indices() or list(range(len(src)))
        cfg.update(learn=(src, idx))
    elif first.rec.belt_indices():
        cfg.update(learn=(first, first.rec.belt_indices()))
    else:
        params = params.replace("background.mode", "plane")
        cfg.update(
            model_source="plane",
            message=f"{first.name} has no belt-only frames: using a support plane "
            "(learn or load a belt model in the Belt tab)",
        )
    cfg["params"] = params
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    prog = "wastseg-studio"
    if not is_loopback(args.host):
        print(
            f"{prog}: warning: listening on {args.host}:{args.port}; studio has no "
            "authentication, anyone who can reach this address can use it",
            file=sys.stderr,
        )
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cfg = configure(args)
        for w in caught:
            print(f"{prog}: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
        from studio.app import Studio, StudioConfig

        app = Studio(StudioConfig(host=args.host, port=args.port, **cfg))
    except WastsegError as exc:
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # the port is taken, the host cannot be bound
        print(f"{prog}: error: cannot listen on {args.host}:{args.port} ({exc})", file=sys.stderr)
        return 2
    # "Ctrl-C stops" even when started from a script in the background, which hands the
    # process SIGINT ignored (and Python then installs no handler of its own).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    print(f"{prog}: open {app.url} in a browser (Ctrl-C stops)", file=sys.stderr)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        # Every edit is already journaled (fsync) before it is acknowledged, so a stop that
        # hangs (a worker thread inside a long compiled call) loses nothing by being cut short.
        watchdog = threading.Timer(STOP_GRACE_S, _force_exit)
        watchdog.daemon = True
        watchdog.start()
        app.stop()
        watchdog.cancel()
    return 0


#: Seconds Ctrl-C waits for a clean stop before the process exits anyway.
STOP_GRACE_S = 10.0


def _force_exit() -> None:
    print("wastseg-studio: stop took too long; exiting (edits are journaled)", file=sys.stderr)
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
