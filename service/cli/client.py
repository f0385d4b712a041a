"""A small client of the REST API, used by the `metarl` command line."""

from __future__ import annotations

import os
import time
from typing import Any

import httpx

DEFAULT_URL = "http://127.0.0.1:8000"


class ApiError(Exception):
    """A non-2xx answer, with the server's reasons made readable."""

    def __init__(self, status: int, detail: Any) -> None:
        self.status = status
        self.detail = detail
        super().__init__(self.describe())

    def describe(self) -> str:
        if isinstance(self.detail, list):  # FastAPI validation errors
            lines = []
            for item in self.detail:
                loc = [str(p) for p in item.get("loc", []) if p != "body"]
                lines.append(f"  {'.'.join(loc) or 'body'}: {item.get('msg')}")
            return f"rejected ({self.status}):\n" + "\n".join(lines)
        return f"error {self.status}: {self.detail}"


class ApiClient:
    def __init__(
        self, url: str | None = None, token: str | None = None, timeout: float = 30
    ) -> None:
        self.url = (url or os.environ.get("METARL_URL") or DEFAULT_URL).rstrip("/")
        token = token or os.environ.get("METARL_API_TOKEN")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def _call(self, method: str, path: str, **kw: Any) -> httpx.Response:
        try:
            response = self.http.request(method, path, **kw)
        except httpx.TransportError as error:
            raise ApiError(
                0, f"cannot reach the service at {self.url} ({error}); is `metarl serve` running?"
            ) from None
        if response.status_code >= 400:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise ApiError(response.status_code, detail)
        return response

    def submit(
        self,
        spec: dict[str, Any],
        idempotency_key: str | None = None,
        priority: int = 0,
        labels: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Queue one experiment; `labels`: its name, tags and note, where given."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        given = {k: v for k, v in (labels or {}).items() if v is not None}
        params = {**({"priority": priority} if priority else {}), **given}
        if "tags" in params:
            params["tag"] = params.pop("tags")
        return self._call("POST", "/experiments", json=spec, headers=headers, params=params).json()

    def set_priority(self, experiment_id: int, priority: int) -> dict[str, Any]:
        return self.change(experiment_id, {"priority": priority})

    def change(self, experiment_id: int, changes: dict[str, Any]) -> dict[str, Any]:
        """PATCH an experiment: its priority, name, tags or note."""
        return self._call("PATCH", f"/experiments/{experiment_id}", json=changes).json()

    def change_sweep(self, sweep_id: int, labels: dict[str, Any]) -> dict[str, Any]:
        """PATCH a sweep's name, tags or note."""
        return self._call("PATCH", f"/sweeps/{sweep_id}", json=labels).json()

    def sweep(self, body: dict[str, Any]) -> dict[str, Any]:
        return self._call("POST", "/sweeps", json=body).json()

    def experiment(self, experiment_id: int) -> dict[str, Any]:
        return self._call("GET", f"/experiments/{experiment_id}").json()

    def experiments(self, **filters: Any) -> dict[str, Any]:
        params = {k: v for k, v in filters.items() if v is not None}
        return self._call("GET", "/experiments", params=params).json()

    def groups(self, group_by: list[str], **filters: Any) -> list[dict[str, Any]]:
        """The runs grouped by these fields, each with the spread of its results."""
        params = {"group_by": group_by, **{k: v for k, v in filters.items() if v is not None}}
        groups: list[dict[str, Any]] = self._call("GET", "/experiment-groups", params=params).json()
        return groups

    def all_experiments(self, **filters: Any) -> list[dict[str, Any]]:
        """Every experiment the filters match, all pages, oldest first."""
        found: list[dict[str, Any]] = []
        while True:
            page = self.experiments(**filters, limit=500, offset=len(found))
            found += page["items"]
            if not page["items"] or len(found) >= page["total"]:
                return found

    def sweep_status(self, sweep_id: int) -> dict[str, Any]:
        return self._call("GET", f"/sweeps/{sweep_id}").json()

    # Everything about one experiment or sweep goes through the links the server returns.

    def _link(self, resource: dict[str, Any], name: str) -> str:
        return str(resource["links"][name])

    def metrics(self, experiment_id: int, after: int | None = None) -> list[dict[str, Any]]:
        params = {} if after is None else {"after": after}
        link = self._link(self.experiment(experiment_id), "metrics")
        rows: list[dict[str, Any]] = self._call("GET", link, params=params).json()
        return rows

    def metrics_csv(self, experiment_id: int) -> str:
        return self._call("GET", self._link(self.experiment(experiment_id), "csv")).text

    def sweep_csv(self, sweep_id: int) -> str:
        return self._call("GET", self._link(self.sweep_status(sweep_id), "csv")).text

    def sweeps(self) -> list[dict[str, Any]]:
        """Every sweep, newest first (up to 500)."""
        found: list[dict[str, Any]] = self._call("GET", "/sweeps", params={"limit": 500}).json()
        return found

    def sweep_report(self, sweep_id: int) -> str:
        """The sweep's report as Markdown."""
        link = self._link(self.sweep_status(sweep_id), "report").replace("format=html", "")
        return self._call("GET", link, params={"format": "md"}).text

    def sweep_looks(self, sweep_id: int) -> bytes:
        """A sequential sweep's looks figure (SVG)."""
        return self._call("GET", self._link(self.sweep_status(sweep_id), "looks")).content

    def policy(self, experiment_id: int, epoch: int | None = None) -> bytes:
        params = {} if epoch is None else {"epoch": epoch}
        link = self._link(self.experiment(experiment_id), "policy")
        return self._call("GET", link, params=params).content

    def video(
        self, experiment_id: int, epoch: int | None = None, goal: int = 0, wait: float = 600
    ) -> bytes:
        """The GIF, asked for again while the service renders it (202), for up to `wait` s."""
        params = {"goal": goal, **({} if epoch is None else {"epoch": epoch})}
        link = self._link(self.experiment(experiment_id), "video")
        deadline = time.monotonic() + wait
        while True:
            response = self._call("GET", link, params=params)
            if response.status_code != 202:
                return response.content
            if time.monotonic() > deadline:
                raise ApiError(202, f"the video is still rendering after {wait:.0f} s")
            time.sleep(float(response.headers.get("retry-after", 2)))

    def cancel(self, experiment_id: int) -> dict[str, Any]:
        link = self._link(self.experiment(experiment_id), "cancel")
        cancelled: dict[str, Any] = self._call("POST", link).json()
        return cancelled

    def cancel_sweep(self, sweep_id: int) -> dict[str, Any]:
        link = self._link(self.sweep_status(sweep_id), "cancel")
        cancelled: dict[str, Any] = self._call("POST", link).json()
        return cancelled

    def retry(self, experiment_id: int) -> dict[str, Any]:
        link = self._link(self.experiment(experiment_id), "retry")
        retried: dict[str, Any] = self._call("POST", link).json()
        return retried
