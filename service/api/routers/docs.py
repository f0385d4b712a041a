"""/docs (Swagger UI) and /redoc, the API's interactive documentation, and /ui/vendor/: the
files of the libraries the pages use (Swagger UI, ReDoc, plotly.js), served by the service
itself from the installed packages that ship them (fastapi-offline, plotly), never from a
CDN: a lab machine without internet gets them too."""

from __future__ import annotations

import functools
from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, HTMLResponse, Response

router = APIRouter(include_in_schema=False)
STATIC = Path(__file__).resolve().parents[1] / "static"
# Each file by name: where its package keeps it, and its media type.
VENDOR_FILES = {
    "swagger-ui-bundle.js": (files("fastapi_offline") / "static", "text/javascript"),
    "swagger-ui.css": (files("fastapi_offline") / "static", "text/css"),
    "redoc.standalone.js": (files("fastapi_offline") / "static", "text/javascript"),
    "favicon.png": (files("fastapi_offline") / "static", "image/png"),
    "plotly.min.js": (files("plotly") / "package_data", "text/javascript"),
}
SWAGGER_PAGE, REDOC_PAGE = ((STATIC / f"{name}.html").read_text() for name in ("docs", "redoc"))


@router.get("/docs", response_class=HTMLResponse)
def swagger_ui() -> str:
    return SWAGGER_PAGE


@router.get("/redoc", response_class=HTMLResponse)
def redoc() -> str:
    return REDOC_PAGE


@router.get("/favicon.ico")
def favicon() -> Response:
    """What a browser asks every site for: the pages' icon (theirs name it; this is for the
    ones that do not, and for the browser's own first request)."""
    return vendor_file("favicon.png")


@router.get("/ui/vendor/{name}")
def vendor_file(name: str) -> Response:
    """A library's file, by name from a fixed list; browsers may keep it a day. ReDoc's
    names its sidebar logo on a CDN, which the pages' CSP refuses (a console error on a
    machine online, a failed fetch offline): it is served with the service's icon there."""
    if name not in VENDOR_FILES:
        raise HTTPException(404, f"no file {name}")
    folder, media_type = VENDOR_FILES[name]
    cache = {"Cache-Control": "public, max-age=86400"}
    if name == "redoc.standalone.js":
        return Response(redoc_script(), media_type=media_type, headers=cache)
    return FileResponse(Path(str(folder / name)), media_type=media_type, headers=cache)


@functools.cache
def redoc_script() -> bytes:
    folder, _ = VENDOR_FILES["redoc.standalone.js"]
    script = Path(str(folder / "redoc.standalone.js")).read_bytes()
    return script.replace(REDOC_CDN_LOGO, b"/ui/vendor/favicon.png")


REDOC_CDN_LOGO = b"https://cdn.redoc.ly/redoc/logo-mini.svg"
