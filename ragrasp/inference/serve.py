"""`ragrasp serve`: a robot cell's grasp server. Loads a trained run once, then answers objects over
local HTTP with the work `ragrasp grasp` does, so the per-object cost is the compute alone (no Python
start-up, no imports, no run loading).

    ragrasp serve --run storage/runs/demo --port 8765
    ragrasp serve --bundle models/mine            (no --run / --bundle: best run in storage, else the shipped bundle)
    curl --data-binary @mug.stl 'http://127.0.0.1:8765/grasp?name=mug.stl&units=mm&k=10'
    curl --data-binary @scan.ply -H 'Accept: application/vnd.apache.parquet' \
         'http://127.0.0.1:8765/grasp?name=scan.ply&up=y&types=1,6&seed=3' -o grasps.parquet

- ``POST /grasp?name=FILE&OPTIONS``: the body is the mesh or cloud file; ``name`` is its file name (the
  extension says the format, the stem names the grasps). OPTIONS are `ragrasp grasp`'s, as query
  parameters: ``k``, ``type``, ``types``, ``tau``, ``table``, ``units``, ``up``, ``camera``, ``seed``,
  ``size``, ``verify=true``. They are parsed by the very argument parser of `ragrasp grasp` and checked
  by its functions (`check_args`, `load_user_object`, `check_table`, `check_run_types`), so every input
  check is the CLI's.
- Reply: JSON (default) with the grasps as rows (29-number poses in the object frame, ranked) and the
  frame metadata; or, with ``?format=parquet`` or ``Accept: application/vnd.apache.parquet``, the very
  Parquet file `ragrasp grasp -o g.parquet` writes.
- Bad input: HTTP 400, JSON ``{"error": "ragrasp grasp: error: <the CLI's one line>"}``; nothing is kept.
- ``?format=view``: JSON whose ``view`` is the 3D viewer's scene data (`ragrasp.inference.serve_view`).
- ``GET /view``: a page to pick a mesh and see its grasps in 3D (orbit / zoom, one panel per type);
  ``GET /viewer/<file>``: the viewer's JavaScript (the project's pinned three.js, nothing from the network).
- ``GET /health``: run, types, load seconds, requests served.
- Binds 127.0.0.1 only. SIGTERM / Ctrl-C stop it after the request in flight. One object is computed at a
  time (a lock): the model and its seeded sampling are not shared between concurrent requests.

Why stdlib `http.server`: one local client, small messages; no new dependency for a thread per request.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from ragrasp.errors import RagraspError

__all__ = ["GraspService", "add_parser", "make_server", "run"]

PARQUET = "application/vnd.apache.parquet"
#: Largest accepted request body [bytes]; a mesh or cloud of a graspable object is far smaller.
MAX_BODY = 256 * 1024 * 1024
#: `ragrasp grasp` options that belong to the server, fixed when it starts, not to a request.
_FIXED = {"out", "o", "run", "bundle", "storage", "no_sheet", "no-sheet", "no_dgb", "no-dgb", "input", "glb"}
#: `ragrasp grasp` options without a value (``?verify=true``).
_FLAGS = {"verify"}


class RequestError(RagraspError, ValueError):
    """A request the grasp options cannot express (missing ``name``, a server-side option, a bad flag value)."""


class _RequestParser(argparse.ArgumentParser):
    """`ragrasp grasp`'s parser, raising instead of printing usage and exiting (one line per error)."""

    def error(self, message: str):
        raise RequestError(message)


def _grasp_parser() -> argparse.ArgumentParser:
    from ragrasp.inference.cli import add_parser

    ap = _RequestParser(prog="ragrasp", add_help=False)
    add_parser(ap.add_subparsers(dest="command", required=True))
    return ap


def request_argv(path: Path, out: Path, params: dict[str, list[str]]) -> list[str]:
    """``ragrasp grasp`` argv for the saved body at ``path`` and the query ``params`` (``name`` / ``format`` removed)."""
    argv = ["grasp", str(path), "-o", str(out), "--no-sheet", "--no-dgb"]
    for key, values in params.items():
        if key in ("name", "format"):
            continue
        if key in _FIXED:
            raise RequestError(f"?{key}=: not a per-request option (the server's run and outputs are fixed when it starts)")
        opt = "-k" if key == "k" else "--" + key.replace("_", "-")
        for v in values:
            if key in _FLAGS:
                if v.lower() in ("", "1", "true", "yes"):
                    argv.append(opt)
                elif v.lower() not in ("0", "false", "no"):
                    raise RequestError(f"?{key}={v}: expected true or false")
            else:
                argv.append(f"{opt}={v}")  # '=' keeps a value like '-z' from reading as an option
    return argv


def _reply_format(params: dict[str, list[str]], accept: str) -> str:
    """'json', 'parquet' or 'view' (the 3D viewer's scene data) from ``?format=`` or the Accept header."""
    fmt = (params.get("format") or [""])[-1].lower()
    if fmt not in ("", "json", "parquet", "view"):
        raise RequestError(f"?format={fmt}: expected json, parquet or view")
    return fmt or ("parquet" if PARQUET in accept else "json")


class GraspService:
    """A trained run (or a model bundle) in memory and the per-object work of `ragrasp grasp` on it."""

    def __init__(self, run, storage_root: Path):
        from ragrasp.inference.sources import load_source, source_settings, source_types

        self.run, self.storage_root = run, Path(storage_root)
        self.types, self.settings = source_types(run), source_settings(run)  # read once, as `run` reads them per call
        self.loaded = load_source(run)
        self.parser = _grasp_parser()
        self.lock = threading.Lock()
        self.served = 0

    def health(self) -> dict:
        return {"status": "ok", "run": str(self.run.run_dir), "models": self.run.describe(),
                "checkpoint": str(self.run.checkpoint),
                "types": list(self.loaded.types), "das": self.loaded.das is not None,
                "load_s": round(self.loaded.seconds, 3), "served": self.served}  # fmt: skip

    def answer(self, params: dict[str, list[str]], body: bytes, accept: str = "") -> tuple[str, bytes, dict]:
        """(content type, reply bytes, request summary) for one object; RagraspError on bad input
        (the message names the posted file by its ``name``, not the server's temporary copy)."""
        import pyarrow.parquet as pq

        from ragrasp.inference.cli import check_args
        from ragrasp.inference.inputs import check_table, load_user_object
        from ragrasp.inference.outputs import write_outputs
        from ragrasp.inference.pipeline import grasp_object
        from ragrasp.inference.request import check_run_types

        names = params.get("name") or [""]
        name = Path(names[-1]).name  # a bare file name: never a path on the server
        if name in ("", ".", "..") or "\x00" in name:
            raise RequestError(f"?name={names[-1]}: expected the posted file's name (its extension says the format), "
                               "e.g. ?name=mug.stl")  # fmt: skip
        fmt = _reply_format(params, accept)
        with tempfile.TemporaryDirectory(prefix="ragrasp-serve-") as tmp:
            src, out = Path(tmp) / name, Path(tmp) / "out" / "grasps.parquet"
            try:
                src.write_bytes(body)
                args = self.parser.parse_args(request_argv(src, out, params))
                t0 = time.perf_counter()
                # the steps of `ragrasp.inference.cli.run`, with the run already resolved and loaded
                c = check_args(args)
                obj = load_user_object(args.input, args.units, args.up, args.camera, args.size)
                check_table(obj, c.request.table_z)
                check_run_types(c.request, self.run.name, self.types)
                req = c.request.with_settings(self.settings)
                obj.path = Path(name)  # the client's file, not our temporary copy (grasp file metadata)
                with self.lock:
                    res = grasp_object(self.loaded, obj, req, storage_root=self.storage_root)
                    self.served += 1
                if fmt == "view":
                    from ragrasp.inference.serve_view import view_payload

                    reply = {"input": name, "n_grasps": len(res), "type_source": res.type_source,
                             "run": str(self.run.run_dir), "view": view_payload(res)}  # fmt: skip
                    reply["seconds"] = round(time.perf_counter() - t0, 3)
                    info = {"name": name, "n_grasps": len(res), "seconds": reply["seconds"]}
                    return "application/json", json.dumps(reply).encode(), info
                paths = write_outputs(res, out, sheet=False, dgb=False)
            except RagraspError as exc:
                raise RequestError(str(exc).replace(str(src), name).replace(tmp + os.sep, "")) from None
            data = paths["grasps"].read_bytes()
            seconds = time.perf_counter() - t0
        info = {"name": name, "n_grasps": len(res), "seconds": round(seconds, 3)}
        if fmt == "parquet":
            return PARQUET, data, info
        import io

        table = pq.read_table(io.BytesIO(data))
        meta = json.loads((table.schema.metadata or {}).get(b"ragrasp_grasp", b"{}"))
        reply = {"input": name, "run": str(self.run.run_dir), "scene_id": res.scene_id, "n_grasps": len(res),
                 "type_source": res.type_source, "plan": {str(k): v for k, v in res.plan.items()},
                 "frame": {"offset": meta.get("frame_offset"), "rotation": meta.get("frame_rotation"),
                           "units": meta.get("units"), "note": "p_input = rotationᵀ (p_obj + offset) / units"},
                 "meta": meta, "notes": res.notes, "timings_s": {k: round(v, 4) for k, v in res.timings.items()},
                 "seconds": round(seconds, 4), "grasps": table.to_pylist()}  # fmt: skip
        return "application/json", json.dumps(reply).encode(), info


class _Handler(BaseHTTPRequestHandler):
    server_version = "ragrasp-serve"
    server: "_Server"

    def _send(self, status: int, ctype: str, data: bytes) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def _json(self, status: int, obj: dict) -> None:
        self._send(status, "application/json", json.dumps(obj).encode())

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        path = urlsplit(self.path).path
        if path == "/health":
            self._json(200, self.server.service.health())
        elif path == "/view":
            from ragrasp.inference.serve_view import viewer_page

            self._send(200, "text/html; charset=utf-8", viewer_page(self.server.service.run.name))
        elif path.startswith("/viewer/") and (found := self._viewer_file(path.removeprefix("/viewer/"))):
            self._send(200, *found)
        else:
            self._json(404, {"error": f"no such endpoint {path}; GET /health, GET /view, POST /grasp?name=FILE"})

    def _viewer_file(self, name: str) -> tuple[str, bytes] | None:
        from ragrasp.inference.serve_view import viewer_asset

        try:
            return viewer_asset(name)
        except RagraspError as exc:  # three.js not installed: say so, as the page would not
            self.log_message("%s", exc)
            return None

    def do_POST(self) -> None:  # noqa: N802
        from ragrasp.errors import one_line

        url = urlsplit(self.path)
        if url.path != "/grasp":
            self._json(404, {"error": f"no such endpoint {url.path}; POST /grasp?name=FILE"})
            return
        try:
            n = int(self.headers.get("Content-Length") or -1)
        except ValueError:
            n = -1
        if n < 0:
            self._json(411, {"error": "ragrasp grasp: error: expected a Content-Length header and the file as the body"})
            return
        if n > MAX_BODY:
            self._json(413, {"error": f"ragrasp grasp: error: body of {n} bytes; at most {MAX_BODY} accepted"})
            return
        body = self.rfile.read(n)
        try:
            params = parse_qs(url.query, keep_blank_values=True)
            ctype, data, info = self.server.service.answer(params, body, self.headers.get("Accept", ""))
        except RagraspError as exc:
            self._json(400, {"error": f"ragrasp grasp: error: {one_line(exc)}"})
            return
        except Exception as exc:  # noqa: BLE001 (the server must keep answering; the traceback goes to its log)
            import traceback

            traceback.print_exc()
            self._json(500, {"error": f"ragrasp serve: internal error: {type(exc).__name__}: {one_line(exc)}"})
            return
        self._send(200, ctype, data)
        self.log_message("%s: %d grasps in %.3f s", info["name"], info["n_grasps"], info["seconds"])

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (http.server's signature)
        sys.stderr.write(f"ragrasp serve: {self.address_string()} {format % args}\n")


class _Server(ThreadingHTTPServer):
    daemon_threads = False  # server_close() waits for the request in flight (graceful stop)
    block_on_close = True

    def __init__(self, port: int, service: GraspService):
        super().__init__(("127.0.0.1", port), _Handler)
        self.service = service


def make_server(service: GraspService, port: int = 0) -> ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1:``port`` (0: a free port; see ``server.server_address``)."""
    return _Server(port, service)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``serve`` on the ``ragrasp`` sub-command parser (stdlib imports only: `--help` stays fast)."""
    p = subparsers.add_parser("serve", help="load a run once, answer grasp requests over local HTTP (robot cells)",
                              description="Load a trained run once, then answer POST /grasp?name=FILE (the mesh or "
                                          "cloud as the body, `ragrasp grasp` options as query parameters) with "
                                          "grasps as JSON or Parquet, on 127.0.0.1 only; GET /view: the grasps in 3D "
                                          "in a browser; GET /health.")  # fmt: skip
    p.add_argument("--run", help="run directory storage/runs/<profile> or its +Comp checkpoint (default: best in storage)")
    p.add_argument("--bundle", help="model bundle folder made by `ragrasp bundle` (default when no run is found: "
                                    "the shipped ragrasp/pretrained/demo)")  # fmt: skip
    p.add_argument("--storage", default=None, help="storage root searched when --run is not given (default: ./storage)")
    p.add_argument("--port", type=int, default=8765, help="TCP port on 127.0.0.1 (0: any free port; default 8765)")
    p.set_defaults(fn=run)
    return p


def run(args) -> int:
    """Load the run, serve until SIGTERM / SIGINT, then finish the request in flight and exit 0."""
    if not 0 <= args.port <= 65535:
        raise RequestError(f"--port {args.port}: expected 0..65535")
    import torch

    from ragrasp import PROJECT_ROOT
    from ragrasp.inference.sources import is_bundle, resolve_source, storage_for

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1") or 1))
    storage = args.storage or (os.path.join(os.getcwd(), "storage") if os.path.isdir("storage") else PROJECT_ROOT / "storage")
    run_ = resolve_source(args.run, args.bundle, storage)
    service = GraspService(run_, storage_for(run_, storage))
    try:
        server = make_server(service, args.port)
    except OSError as exc:
        raise RequestError(f"--port {args.port}: cannot listen on 127.0.0.1:{args.port} ({exc.strerror or exc})") from None

    def stop(signum, _frame):
        print(f"ragrasp serve: {signal.Signals(signum).name}, stopping", file=sys.stderr, flush=True)
        threading.Thread(target=server.shutdown, daemon=True).start()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    host, port = server.server_address[:2]
    print(f"ragrasp serve: models: {run_.describe()}", flush=True)
    what = run_.name if is_bundle(run_) else f"run {run_.name}"
    print(f"ragrasp serve: {what} loaded in {service.loaded.seconds:.1f} s; listening on http://{host}:{port} "
          "(POST /grasp?name=FILE, GET /view, GET /health)", flush=True)  # fmt: skip
    try:
        server.serve_forever(poll_interval=0.2)
    finally:
        server.server_close()
    print(f"ragrasp serve: stopped after {service.served} objects", flush=True)
    return 0
