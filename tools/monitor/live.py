"""The monitor's Rerun recorder: a file, a live viewer, or both (``--rerun-serve`` / ``--rerun-connect``).

:func:`open_recorder` builds the :class:`~formation.tools.recording.TeamRecorder` the monitor streams
to (starting the live web viewer when asked to serve one); :func:`close_recorder` closes it and then
stops that viewer, so the recording is complete before the viewer goes.
"""

from __future__ import annotations

import logging
from typing import Any

from formation.net.shell import ProcessShell
from formation.options import MonitorOptions

log = logging.getLogger("formation.monitor")


def open_recorder(options: MonitorOptions, shell: ProcessShell) -> Any:
    """The monitor's TeamRecorder (None: nothing to record): to ``options.recording_path`` and/or a
    live viewer (``--rerun-connect URL``, or ``--rerun-serve PORT``: a LiveServer started here)."""
    rec_opts = options.recording
    if not rec_opts.enabled:
        return None
    path = options.recording_path
    if path is None and rec_opts.serve_port is None and rec_opts.connect_url is None:
        return None
    from formation.tools.recording import TeamRecorder

    connect = rec_opts.connect_url
    server = None
    if rec_opts.serve_port is not None:
        from formation.tools.viewer import LiveServer

        server = LiveServer(rec_opts.serve_port, rec_opts.serve_port + 1)
        connect = server.grpc_url
        log.info(
            "live view: open %s (a native viewer: rerun %s); it ends with the run, the recording stays in the file",
            server.web_url,
            server.grpc_url,
        )
    rec = TeamRecorder(
        shell.scenario,
        path=path,
        connect_url=connect,
        recording_id=options.process.namespace,
        wall_time=shell.clock == "wall",
    )
    rec.live_server = server  # stopped by close_recorder, after the recorder
    return rec


def close_recorder(recorder: Any) -> None:
    """Close ``recorder`` (None: nothing to do), then stop the live viewer it streamed to, if any."""
    if recorder is None:
        return
    recorder.close()
    if recorder.live_server is not None:
        recorder.live_server.stop()
