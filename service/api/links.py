"""An experiment's and a sweep's links, each the path of the route that serves it.

A link names its route (the endpoint function's name), and the route's own template gives
the path (`url_path_for`), so a route that moves takes its links with it, and a link to a
route that does not exist fails when the app is built, not when a client follows it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fastapi import FastAPI

ID = "{id}"  # where the resource's id goes in a link's template


@dataclass(frozen=True)
class Link:
    route: str  # the endpoint's name
    path: dict[str, str] = field(default_factory=dict)  # the route's path parameters
    query: str = ""


def experiment_link(route: str, **path: str) -> Link:
    return Link(route, {"experiment_id": ID, **path})


def sweep_link(route: str, **path: str) -> Link:
    return Link(route, {"sweep_id": ID, **path})


EXPERIMENT_LINKS = {
    "self": experiment_link("read_experiment"),
    "metrics": experiment_link("read_metrics"),
    "csv": experiment_link("read_metrics_csv"),
    "plot": experiment_link("experiment_plot", fmt="svg"),
    "policy": experiment_link("experiment_policy"),
    "video": experiment_link("experiment_video"),
    "cancel": experiment_link("cancel_experiment"),
    "retry": experiment_link("retry_experiment"),
    "page": experiment_link("experiment_page"),
}
SWEEP_LINKS = {
    "self": sweep_link("read_sweep"),
    "csv": sweep_link("read_sweep_csv"),
    "plot": sweep_link("sweep_plot", fmt="svg"),
    "looks": sweep_link("sweep_looks_plot", fmt="svg"),
    "cancel": sweep_link("cancel_sweep"),
    "report": Link("sweep_report", {"sweep_id": ID}, "format=html"),
    "compare": Link("compare_page", query=f"sweep={ID}"),
}


def templates(app: FastAPI, links: dict[str, Link]) -> dict[str, str]:
    """Each link's path with `{id}` in it, from the app's routes (NoMatchFound if one is
    missing)."""
    out = {}
    for rel, link in links.items():
        path = str(app.url_path_for(link.route, **link.path))
        out[rel] = f"{path}?{link.query}" if link.query else path
    return out


@dataclass(frozen=True)
class Links:
    """The links of an experiment and of a sweep, and the pages that list and compare them,
    as the app's routes serve them."""

    experiments: dict[str, str]
    sweeps: dict[str, str]
    dashboard: str
    compare: str

    @classmethod
    def of(cls, app: FastAPI) -> Links:
        return cls(
            templates(app, EXPERIMENT_LINKS),
            templates(app, SWEEP_LINKS),
            str(app.url_path_for("dashboard")),
            str(app.url_path_for("compare_page")),
        )

    def compared(self, experiment_ids: list[int]) -> str:
        """The comparison page of these runs."""
        return f"{self.compare}?ids={','.join(map(str, experiment_ids))}"

    def experiment(self, experiment_id: int) -> dict[str, str]:
        return {rel: t.replace(ID, str(experiment_id)) for rel, t in self.experiments.items()}

    def sweep(self, sweep_id: int) -> dict[str, str]:
        return {rel: t.replace(ID, str(sweep_id)) for rel, t in self.sweeps.items()}
