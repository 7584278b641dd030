"""Settings of the REST server, read from the environment (prefix ``PARTGRASP_``).

One pydantic-settings class; build it where the process starts
(``Settings()`` reads the environment, keyword arguments override) and pass it
to :func:`server.app.create_app` and :func:`server.serve.serve`. Nothing reads
the environment at import time.

=============================  =================================  ==========================
variable                       meaning                            default
=============================  =================================  ==========================
``PARTGRASP_HOME``             data folder holding the store      ``~/.local/share/partgrasp``
``PARTGRASP_HOST``             interface the REST API binds       ``127.0.0.1``
``PARTGRASP_API_PORT``         REST API port (0 = any free one)   ``8000``
``PARTGRASP_UI_HOST``          interface the labelling UI binds   ``127.0.0.1``
``PARTGRASP_UI_PORT``          labelling UI port                  ``8080``
``PARTGRASP_MAX_UPLOAD_BYTES`` largest request body accepted      ``33554432`` (32 MiB)
``PARTGRASP_MAX_FACES``        largest uploaded mesh, faces       ``200000``
``PARTGRASP_MAX_TRANSFER_FACES`` largest mesh segmented per       ``50000``
                               transfer request
``PARTGRASP_MAX_MESH_SHELLS``  separate shells of an uploaded     ``64``
                               mesh (after debris is dropped)
``PARTGRASP_MAX_MESH_NODES``   nodes of an uploaded GLB, and the  ``10000``
                               mesh primitives they place
``PARTGRASP_MAX_MESH_DEPTH``   how deeply a GLB's nodes nest      ``32``
``PARTGRASP_MAX_MESH_ACCESSORS`` accessors, buffer views, meshes  ``10000``
                               and primitives of a GLB
``PARTGRASP_REPORTS_DIR``      evaluation reports served at       ``<home>/reports``
                               ``/reports/``
``PARTGRASP_AUTH``             require API keys (``false`` only   ``true``
                               for local experiments)
``PARTGRASP_SERVER_TIMING``    add a ``Server-Timing`` header     ``false``
                               (the app's own time per request)
``PARTGRASP_MAX_CONNECTIONS``  open HTTP connections; beyond,     ``256``
                               503 + ``Retry-After`` at once
``PARTGRASP_MAX_CONNECTIONS_PER_CLIENT`` open connections from    ``64``
                               one client address; beyond, 503
``PARTGRASP_REQUEST_TIMEOUT_S`` time to receive a request's head  ``30``
                               and body; beyond, 408 and closed
``PARTGRASP_KEEP_ALIVE_S``     idle time of a keep-alive          ``5``
                               connection between requests
``PARTGRASP_MAX_HEAVY_REQUESTS`` transfers (mesh, cloud,          ``2``
                               simulate) and uploads at once;
                               beyond, 503 + ``Retry-After``
``PARTGRASP_MAX_RUNNING_JOBS`` background jobs running at once;   ``2``
                               beyond, ``POST /jobs`` gets 429
                               + ``Retry-After``
``PARTGRASP_MIN_FREE_BYTES``   free disk space under which        ``16777216`` (16 MiB)
                               ``/health`` answers 503
``PARTGRASP_CHECK_DB``         ``serve`` runs ``PRAGMA            ``true``
                               quick_check`` first and refuses a
                               damaged store
=============================  =================================  ==========================
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of the REST API and of ``partgrasp serve``; see the module docstring."""

    model_config = SettingsConfigDict(env_prefix="PARTGRASP_", extra="ignore", frozen=True)

    home: Path | None = Field(
        default=None,
        description="data folder with partgrasp.sqlite (None: $PARTGRASP_HOME, else "
        "~/.local/share/partgrasp)",
    )
    host: str = Field(default="127.0.0.1", description="interface the REST API binds")
    api_port: int = Field(default=8000, ge=0, le=65535, description="REST API port")
    ui_host: str = Field(
        default="127.0.0.1",
        description="interface the labelling UI binds (apart from the API's: exposing the API "
        "with host 0.0.0.0 leaves the UI on loopback)",
    )
    ui_port: int = Field(default=8080, ge=0, le=65535, description="labelling UI port")
    max_upload_bytes: int = Field(
        default=32 * 2**20, ge=1024, description="largest request body accepted (413 above)"
    )
    max_faces: int = Field(default=200_000, ge=4, description="largest uploaded mesh, in faces")
    max_transfer_faces: int = Field(
        default=50_000, ge=4, description="largest mesh a transfer request may segment"
    )
    # checked on what a mesh file declares, before it is built (planner.mesh_limits)
    max_mesh_shells: int = Field(
        default=64, ge=1, description="separate shells of an uploaded mesh, debris dropped"
    )
    max_mesh_nodes: int = Field(
        default=10_000, ge=1, description="nodes of an uploaded GLB and the primitives they place"
    )
    max_mesh_depth: int = Field(default=32, ge=1, description="how deeply a GLB's nodes nest")
    max_mesh_accessors: int = Field(
        default=10_000, ge=1,
        description="accessors, buffer views, meshes and primitives of an uploaded GLB",
    )
    reports_dir: Path | None = Field(
        default=None, description="folder served at /reports/ (None: <home>/reports)"
    )
    auth: bool = Field(default=True, description="require API keys (X-API-Key header)")
    server_timing: bool = Field(
        default=False,
        description="answer every request with a Server-Timing header (app;dur=<ms>): the "
        "time from the request reaching the app to its response head (bench/api.py reads it)",
    )

    max_connections: int = Field(
        default=256, ge=1, le=100_000,
        description="open HTTP connections; a connection beyond is answered 503 and closed")
    max_connections_per_client: int = Field(
        default=64, ge=1, le=100_000,
        description="open HTTP connections from one client address (503 beyond)")
    request_timeout_s: float = Field(
        default=30.0, gt=0, le=3600,
        description="time to receive a request's head and body (408 and closed beyond)")
    keep_alive_s: int = Field(
        default=5, ge=1, le=3600, description="idle time of a keep-alive connection")
    max_heavy_requests: int = Field(
        default=2, ge=1, le=1000,
        description="mesh, cloud and simulated transfers and uploads running at once "
        "(503 + Retry-After beyond)")
    max_running_jobs: int = Field(
        default=2, ge=1, le=1000,
        description="background jobs queued or running at once (POST /jobs gets 429 beyond)")
    min_free_bytes: int = Field(
        default=16 * 2**20, ge=0,
        description="free disk space of the data folder under which /health answers 503")
    check_db: bool = Field(
        default=True, description="serve: run PRAGMA quick_check first, refuse a damaged store")

    def resolved_home(self) -> Path:
        """The data folder: ``home`` if set, else the store's default (``$PARTGRASP_HOME``)."""
        from db.store import default_home

        return Path(self.home).expanduser() if self.home is not None else default_home()

    def resolved_reports_dir(self) -> Path:
        """Folder of the evaluation reports served at ``/reports/``."""
        if self.reports_dir is not None:
            return Path(self.reports_dir).expanduser()
        return self.resolved_home() / "reports"
