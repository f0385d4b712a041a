"""Run the app under uvicorn with a two-stage shutdown."""

from __future__ import annotations

import logging
import os
import sys
from types import FrameType

import uvicorn

from service.api.app import create_app
from service.api.redaction import AccessLogRedaction
from service.settings import Settings
from service.storage.db import printable_url


class GracefulServer(uvicorn.Server):
    """First SIGTERM/SIGINT: finish the running epochs, checkpoint, release the leases, exit.
    A second one exits at once; those experiments resume from their last checkpoints."""

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if self.should_exit:
            print("second signal: exiting now", file=sys.stderr, flush=True)
            os._exit(1)
        print(
            "shutting down: finishing the running epochs (signal again to exit now)",
            file=sys.stderr,
            flush=True,
        )
        super().handle_exit(sig, frame)
        # uvicorn re-raises the signal after shutting down (exit status -15); the shutdown
        # here is complete and orderly, so the process exits 0 instead.
        self._captured_signals.clear()


def serve(settings: Settings) -> None:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    print(
        f"metarl serving on http://{settings.host}:{settings.port} "
        f"(database {printable_url(settings.resolved_database_url)})",
        flush=True,
    )
    config = uvicorn.Config(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="info",
        access_log=settings.access_log,
    )
    # After uvicorn's Config, which configures its loggers.
    logging.getLogger("uvicorn.access").addFilter(AccessLogRedaction(settings.api_token))
    GracefulServer(config).run()
