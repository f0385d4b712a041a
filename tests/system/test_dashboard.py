"""The dashboard in a real headless Chromium (Debian's chromium + chromedriver, via selenium)."""

import json
import os
import shutil
import time
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import httpx
import pytest

from core.specs.presets import TINY_FIELDS
from tests.conftest import ROOT, wait_for
from tests.system.conftest import Server, metarl

CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
if not Path(CHROMEDRIVER).exists():
    if os.environ.get("CI"):
        raise RuntimeError("CI must install Debian's chromium and chromium-driver")
    pytest.skip("chromium-driver is not installed", allow_module_level=True)

from selenium import webdriver  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import Select  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.subprocess, pytest.mark.ray]

ARTIFACTS = ROOT / "artifacts"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("dashboard")).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def browser():
    options = webdriver.ChromeOptions()
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1400,1200",
    ):
        options.add_argument(flag)
    options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # the console, read back
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    yield driver
    driver.quit()


def test_dashboard_lists_progress_validates_submits_and_cancels(server, browser):
    api = httpx.Client(base_url=server.url, timeout=30)
    long = api.post(
        "/experiments", json={"task": "reach-v3", **TINY_FIELDS, "epochs": 300, "eval_every": 0}
    ).json()
    wait_for(
        lambda: api.get(f"/experiments/{long['id']}").json()["epochs_done"] >= 1,
        what="training to start",
    )

    browser.get(server.url + "/")
    row = f'tr[data-id="{long["id"]}"]'

    def text(selector: str) -> str | None:
        # One script call: the table is re-rendered every 2 s, so an element found in one
        # call can be stale by the next.
        return browser.execute_script(
            "const e = document.querySelector(arguments[0]); return e && e.textContent;",
            selector,
        )

    def epochs_shown():
        shown = text(f"{row} .epochs")
        return int(shown.split("/")[0]) if shown else None

    first = wait_for(epochs_shown, timeout=60, what="the running experiment in the page")
    assert text(f"{row} .status") == "running"
    wait_for(lambda: (epochs_shown() or 0) > first, timeout=120, what="progress to advance")
    wait_for(
        lambda: (
            "plot.svg"
            in (browser.execute_script("return document.getElementById('curve').src") or "")
        ),
        what="the live curve",
    )

    form = browser.find_element(By.ID, "submit")
    epochs = form.find_element(By.NAME, "epochs")
    epochs.clear()
    epochs.send_keys("-3")
    before = api.get("/experiments").json()["total"]
    form.find_element(By.CSS_SELECTOR, "button").click()
    error = wait_for(lambda: text('[data-for="epochs"]'), what="the error next to the field")
    assert "greater than or equal to 1" in error
    assert api.get("/experiments").json()["total"] == before

    Select(form.find_element(By.NAME, "algorithm")).select_by_visible_text("maml-spsa-delta")
    epochs.clear()
    epochs.send_keys("1")
    settings = form.find_element(By.NAME, "settings")
    settings.clear()
    settings.send_keys('{"meta_batch_size": 2, "episodes_per_task": 1, "max_episode_steps": 20}')
    form.find_element(By.CSS_SELECTOR, "button").click()
    result = wait_for(
        lambda: "created" in (t := browser.find_element(By.ID, "submit-result").text) and t,
        what="the created experiment",
    )
    created = int(result.split()[-1])
    body = api.get(f"/experiments/{created}").json()
    assert body["algorithm"] == "maml-spsa-delta" and body["epochs_total"] == 1

    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "dashboard.png"))

    browser.execute_script("document.querySelector(arguments[0]).click()", f"{row} button.cancel")
    wait_for(
        lambda: api.get(f"/experiments/{long['id']}").json()["cancel_requested"],
        what="the cancel button to work",
    )
    assert (ARTIFACTS / "dashboard.png").stat().st_size > 10_000


def test_newest_experiments_come_first_and_older_ones_page_in_with_filters(server, browser):
    api = httpx.Client(base_url=server.url, timeout=30)
    sweep = api.post(
        "/sweeps",
        json={
            "tasks": ["push-v3", "pick-place-v3", "window-open-v3"],
            "algorithms": ["maml"],
            "seeds": list(range(77)),  # 231 experiments
            "settings": {**TINY_FIELDS, "epochs": 1},
        },
    ).json()
    ids = sorted(e["id"] for e in sweep["experiments"])
    sequential = {  # a sweep with a stopping rule: its state under its status
        "tasks": ["reach-v3"],
        "algorithms": ["maml", "maml-spsa-delta"],
        "seeds": [0, 1],
        "settings": {**TINY_FIELDS, "epochs": 1},
        "stopping_rule": {"arms": ["maml-spsa-delta", "maml"], "margin": 0.1},
    }
    assert api.post("/sweeps", json=sequential).status_code == 201
    browser.get(server.url + "/")

    def shown(experiment_id: int) -> bool:
        return browser.execute_script(
            "return !!document.querySelector(arguments[0])", f'tr[data-id="{experiment_id}"]'
        )

    def info() -> str:
        return browser.execute_script("return document.getElementById('page-info').textContent")

    wait_for(lambda: shown(ids[-1]), timeout=60, what="the newest experiment on the first page")
    assert not shown(ids[0]) and "newest first" in info()
    # The sweep's status in words beside its bar, not the counts' JSON; and a curve shown
    # (a running experiment's, or the newest's): never an image without a source.
    words = wait_for(  # the sweeps table is fetched after the experiments table is drawn
        lambda: browser.execute_script(
            "return [...document.querySelectorAll('#sweeps .sweep-status')].map(e => e.textContent)"
        ),
        what="the sweeps table",
    )
    assert all("{" not in w and w.split()[0].isdigit() for w in words), words
    assert any(w.endswith(("queued", "running", "succeeded")) for w in words), words
    rules = browser.execute_script(
        "return [...document.querySelectorAll('#sweeps .stopping-rule')]"
        ".map(e => [e.textContent.replace(/\\s+/g, ' ').trim(), e.title])"
    )
    first_look = "No look yet: the first is after 2 pairs"
    assert rules == [["stopping rule: running, 0 pairs complete", first_look]], rules
    wait_for(
        lambda: "plot.svg" in browser.execute_script("return document.getElementById('curve').src"),
        what="a curve with nothing picked",
    )
    assert browser.execute_script("return document.getElementById('no-curve').hidden")
    for _ in range(10):  # 50 a page: the oldest of the sweep is a few pages down
        if shown(ids[0]):
            break
        browser.execute_script("document.getElementById('older').click()")
        time.sleep(1.0)  # the next page is fetched and rendered
    assert shown(ids[0]), info()
    browser.execute_script(
        "const s = document.querySelector('#filters [name=sweep]'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('change'));",
        str(sweep["id"]),
    )
    wait_for(lambda: info().endswith("of 231, newest first"), timeout=20, what="the sweep filter")
    wait_for(lambda: shown(ids[-1]), timeout=20, what="the sweep's newest first")


def run_first(api: httpx.Client, spec: dict) -> dict:
    """Submit ahead of the queue (the paging test's sweep of 231 may still be waiting there)
    and wait for the experiment to succeed."""
    created = api.post("/experiments", params={"priority": 10}, json=spec).json()
    return wait_for(
        lambda: (
            (e := api.get(f"/experiments/{created['id']}").json())["status"] == "succeeded" and e
        ),
        timeout=300,
        what=f"experiment {created['id']} to finish",
    )


def test_an_experiment_page_shows_its_history_spec_curves_table_and_downloads(server, browser):
    api = httpx.Client(base_url=server.url, timeout=30)
    weighted = {
        "task": "reach-v3",
        **TINY_FIELDS,
        "algorithm": "maml-spsa-delta",
        "weighting": {"kind": "tilted", "warmup_epochs": 1},
    }
    done = run_first(api, weighted)
    browser.get(server.url + done["links"]["page"])

    wait_for(
        lambda: (
            browser.execute_script("return document.getElementById('status').textContent")
            == "succeeded"
        ),
        what="the page to load",
    )
    wait_for(
        lambda: (
            browser.execute_script("return document.querySelectorAll('#metrics tbody tr').length")
            == 2
        ),
        what="the metric table",
    )
    spec = browser.execute_script(
        "return Object.fromEntries([...document.querySelectorAll('#spec tr')]"
        ".map(r => [r.cells[0].textContent, r.cells[1].textContent]))"
    )
    assert spec["task"] == '"reach-v3"' and json.loads(spec["weighting"])["kind"] == "tilted"
    header = "return document.getElementById('final-header').textContent"
    assert browser.execute_script(header) == "final (2 of 50 held-out)"  # what it ran on
    assert spec.keys() == done["spec"].keys()  # the whole resolved spec
    assert chart_lines(browser, "chart-success") == ["train pre", "train post", "meta-test"]
    check_chart_axes_and_hover(browser, "chart-success", "epoch (from 0)", "success rate")
    assert not browser.execute_script("return document.getElementById('weights-figure').hidden")
    note = browser.execute_script(
        "return document.querySelector('#chart-weights .annotation').textContent"
    )
    assert note.startswith(("largest spread (max − min) ", "no spread")), note
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "experiment-charts.png"))
    # Any metric, smoothed, on the wall-clock axis: the stored rows' own numbers, drawn.
    rows = api.get(f"/experiments/{done['id']}/metrics").json()
    for control, value in (("metric", "policy_std"), ("axis", "wall"), ("smooth", "0.5")):
        choose(browser, control, value)
    assert view_of(browser) == {"metric": "policy_std", "axis": "wall", "smooth": "0.5"}
    drawn = browser.execute_script(
        "const t = document.getElementById('chart-any').data[0]; return [t.x, t.y]"
    )
    first, second = (r["policy_std"] for r in rows)
    assert drawn[1] == pytest.approx([first, 0.5 * first + 0.5 * second])
    wall = [
        rows[0]["epoch_seconds"] / 60,
        (rows[0]["epoch_seconds"] + rows[1]["epoch_seconds"]) / 60,
    ]
    assert drawn[0] == pytest.approx(wall)
    wall_title = "wall-clock minutes (the epochs' seconds, summed)"
    check_chart_axes_and_hover(browser, "chart-any", wall_title, "policy_std", hover_names=False)
    # The address is the view: back undoes the last choice, forward redoes it, and the link
    # opened again draws the same.
    view = browser.current_url
    browser.back()
    wait_for(lambda: control_values(browser, "smooth") == ["0"], what="back")
    assert view_of(browser) == {"metric": "policy_std", "axis": "wall"}
    browser.forward()
    wait_for(lambda: control_values(browser, "smooth") == ["0.5"], what="forward")
    browser.get(server.url + done["links"]["page"])
    wait_for(lambda: chart_lines(browser, "chart-any") == ["train_return_post"], what="default")
    browser.get(view)
    wait_for(lambda: chart_lines(browser, "chart-any") == ["policy_std"], what="the view")
    assert control_values(browser, "metric", "axis", "smooth") == ["policy_std", "wall", "0.5"]
    browser.get(server.url + done["links"]["page"] + "?metric=no_such_column")
    wait_for(lambda: chart_lines(browser, "chart-any") == ["train_return_post"], what="default")
    # One kept policy per meta-tested epoch (every epoch here), each a real download.
    kept = browser.execute_script(
        "return [...document.querySelectorAll('a.kept')].map(a => a.href)"
    )
    assert len(kept) == 2 and api.get(kept[-1]).status_code == 200
    history = browser.execute_script(
        "return [...document.querySelectorAll('#history tr')].map(r => r.textContent)"
    )
    assert any("claimed" in h for h in history)
    # Videos rendered in the background on request, side by side in the panel: the latest
    # policy on goal 0, then the policy after epoch 0 on goal 1.
    shown = "return [...document.querySelectorAll('#media img.video')].map(v => v.naturalWidth)"
    browser.execute_script("document.getElementById('render').click()")
    wait_for(lambda: browser.execute_script(shown) == [240], timeout=180, what="the video")
    browser.execute_script(
        "document.getElementById('video-epoch').value = '0';"
        "document.getElementById('goal').value = 1;"
        "document.getElementById('render').click()"
    )
    wait_for(lambda: browser.execute_script(shown) == [240, 240], timeout=180, what="two videos")
    captions = browser.execute_script(
        "return [...document.querySelectorAll('#media figcaption')].map(c => c.textContent)"
    )
    assert [c.split(" remove")[0] for c in captions] == [
        "latest policy, goal 0",
        "policy after epoch 0, goal 1",
    ]
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "experiment.png"))

    for bad in ("abc", "9" * 40):  # not an id: refused by its form alone
        missing = api.get(f"/ui/experiments/{bad}")
        assert missing.status_code == 404 and f"No experiment {bad}" in missing.text
    # An id that names nothing: the shell is the same for every id, its script says so.
    browser.get(server.url + "/ui/experiments/999999")
    wait_for(lambda: title_of(browser) == "No experiment 999999", timeout=30, what="not found")


def choose(browser, control: str, value: str) -> None:
    """Set a control as a user would: its value, then its change event."""
    browser.execute_script(
        "const c = document.getElementById(arguments[0]); c.value = arguments[1];"
        "c.dispatchEvent(new Event('change'))",
        control,
        value,
    )


def control_values(browser, *controls: str) -> list[str]:
    return browser.execute_script(
        "return arguments[0].map(id => document.getElementById(id).value)", list(controls)
    )


def view_of(browser, leave_out: tuple[str, ...] = ("ids", "sweep")) -> dict[str, str]:
    """The page address's parameters, but those naming what a compare page shows."""
    query = parse_qs(urlparse(browser.current_url).query)
    return {k: v[0] for k, v in query.items() if k not in leave_out}


def title_of(browser) -> str:
    return browser.execute_script(
        "const t = document.getElementById('title'); return t ? t.textContent : '';"
    )


def test_an_ml10_experiment_runs_on_ray_and_its_page_shows_success_by_class(server, browser):
    """A tiny ML10 run through the service (rollout actors with an env per class met), its
    per-class columns over REST and CSV, and the page's tables of the set's classes."""
    api = httpx.Client(base_url=server.url, timeout=30)
    fields = {
        **TINY_FIELDS,
        "task": "ML10",
        "epochs": 1,
        "meta_batch_size": 10,
        "max_episode_steps": 20,
        "n_test_tasks": 5,
        "final_test_tasks": 5,
    }
    done = run_first(api, fields)
    (row,) = api.get(done["links"]["metrics"]).json()
    assert len(row["train_success_by_class"]) == 10 and len(row["test_success_by_class"]) == 5
    assert len(row["final_test_success_by_class"]) == 5
    assert "train_success_by_class" in api.get(done["links"]["csv"]).text.splitlines()[0]

    browser.get(server.url + done["links"]["page"])
    wait_for(
        lambda: (
            browser.execute_script(
                "return !document.getElementById('by-class').hidden"
                " && document.querySelectorAll('#test-classes tbody tr').length"
            )
            == 5
        ),
        what="the per-class tables",
    )
    train = browser.execute_script(
        "return [...document.querySelectorAll('#train-classes tbody tr')]"
        ".map(r => [r.cells[0].textContent, r.cells[1].textContent])"
    )
    assert [name for name, _ in train][:3] == ["reach-v3", "push-v3", "pick-place-v3"]
    assert len(train) == 10 and all(value != "" for _, value in train)
    held_out = browser.execute_script(
        "return [...document.querySelectorAll('#test-classes tbody tr')]"
        ".map(r => r.cells[0].textContent)"
    )
    assert "reach-v3" not in held_out and "door-close-v3" in held_out
    header = "return document.getElementById('final-header').textContent"
    assert browser.execute_script(header) == "final (5 per held-out class)"
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "experiment-ml10.png"))


def chart_lines(browser, chart: str) -> list[str]:
    """The names of a plotly chart's lines, as its legend lists them."""
    return browser.execute_script(
        "return (document.getElementById(arguments[0]).data || [])"  # [] until drawn
        ".filter(t => t.showlegend !== false).map(t => t.name)",
        chart,
    )


def check_chart_axes_and_hover(
    browser, chart: str, x_title: str, y_title: str, hover_names: bool = True
) -> None:
    """Ticks on both axes, their titles, and the values shown under the pointer (with the
    line's name where the chart has several)."""
    found = browser.execute_script(
        "const c = document.getElementById(arguments[0]);"
        "return [c.querySelectorAll('.xtick').length, c.querySelectorAll('.ytick').length,"
        " c.querySelector('.g-xtitle').textContent, c.querySelector('.g-ytitle').textContent]",
        chart,
    )
    assert found[0] >= 2 and found[1] >= 3 and found[2:] == [x_title, y_title], found
    hover = browser.execute_script(
        "const c = document.getElementById(arguments[0]);"
        "Plotly.Fx.hover(c, {xval: c.data[c.data.length - 1].x[0]});"
        "return c.querySelector('.hoverlayer').textContent",
        chart,
    )
    last = chart_lines(browser, chart)[-1]
    assert (last in hover) if hover_names else any(c.isdigit() for c in hover), hover


def finished_sweep(api: httpx.Client, tasks: list[str]) -> dict:
    """tasks x (maml, maml-spsa-delta) x seeds 0 and 1, one epoch each, run ahead of the
    paging test's sweep; the sweep once every run succeeded."""
    sweep = api.post(
        "/sweeps",
        json={
            "tasks": tasks,
            "algorithms": ["maml", "maml-spsa-delta"],
            "seeds": [0, 1],
            "settings": {**TINY_FIELDS, "epochs": 1, "weighting": {"warmup_epochs": 0}},
            "priority": 10,
        },
    ).json()
    size = len(tasks) * 4
    return wait_for(
        lambda: (
            (s := api.get(f"/sweeps/{sweep['id']}").json())["counts"] == {"succeeded": size} and s
        ),
        timeout=150 * size,
        what="the sweep to finish",
    )


def test_a_comparison_page_puts_arms_side_by_side(server, browser):
    api = httpx.Client(base_url=server.url, timeout=30)
    sweep = finished_sweep(api, ["reach-v3"])
    browser.get(server.url + sweep["links"]["compare"])

    wait_for(
        lambda: (
            "Evaluation"
            in browser.execute_script("return document.getElementById('report').textContent")
        ),
        what="the report",
    )
    # One epoch from uniform weights: the weighted arm's curve is maml's, and says so.
    about = browser.execute_script("return document.getElementById('about').textContent")
    assert about.startswith(f"Sweep {sweep['id']}: reach-v3 × maml, maml-spsa-delta × seeds 0, 1")
    assert chart_lines(browser, "curves") == [
        "maml (n=2)",
        "maml-spsa-delta (n=2) = maml, drawn dotted",
    ]
    # One band for the two: the twin's own, stacked on it, would hide the mean.
    bands = "return document.getElementById('curves').data.filter(t => t.fill === 'tonexty')"
    assert [b["name"] for b in browser.execute_script(bands)] == ["maml ± sd"]
    check_chart_axes_and_hover(browser, "curves", "epoch (from 0)", "meta-test success")
    # Only the fields that differ between the four runs.
    differing = browser.execute_script(
        "return [...document.querySelectorAll('#spec-diff th')].map(t => t.textContent)"
    )
    assert differing == ["experiment", "algorithm", "seed"]
    # Any metric at a chosen epoch: epoch 0's meta-test of each arm, mean over its 2 seeds.
    browser.execute_script(
        "const e = document.getElementById('epoch');"
        "e.value = 0; e.dispatchEvent(new Event('input'))"
    )
    rows = api.get(f"/sweeps/{sweep['id']}").json()["experiments"]
    maml = [e["id"] for e in rows if e["algorithm"] == "maml"]
    first = [api.get(f"/experiments/{i}/metrics").json()[0]["test_success"] for i in maml]
    shown = browser.execute_script(
        "return document.querySelector('#at-epoch tr[data-arm=\"maml\"] .mean').textContent"
    )
    assert shown == f"{sum(first) / 2:.3f}"
    assert "(n=2)" in browser.execute_script("return document.getElementById('report').textContent")
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "compare.png"))
    # Any metric on the wall-clock axis, the median and interquartile range over seeds:
    # the band is the stored rows' quantiles, x the runs' mean minutes, the view the address.
    for control, value in (("metric", "train_return_post"), ("axis", "wall"), ("aggregate", "iqr")):
        choose(browser, control, value)
    assert view_of(browser) == {"metric": "train_return_post", "axis": "wall", "aggregate": "iqr"}
    firsts = [api.get(f"/experiments/{i}/metrics").json()[0] for i in maml]
    low, high = sorted(r["train_return_post"] for r in firsts)
    drawn = browser.execute_script(
        "return document.getElementById('curves').data"
        ".filter(t => t.legendgroup === 'line-0').map(t => [t.name, t.x[0], t.y[0]])"
    )
    minutes = sum(r["epoch_seconds"] for r in firsts) / 2 / 60
    assert [d[0] for d in drawn] == [
        "maml (n=2) high",
        "maml interquartile range",
        "maml (n=2)",
    ]
    assert [d[2] for d in drawn] == pytest.approx(
        [low + 0.75 * (high - low), low + 0.25 * (high - low), (low + high) / 2]
    )
    assert all(d[1] == pytest.approx(minutes) for d in drawn)
    check_chart_axes_and_hover(
        browser, "curves", "wall-clock minutes (the epochs' seconds, summed)", "train_return_post"
    )
    view = browser.current_url
    choose(browser, "aggregate", "ci")
    browser.back()
    wait_for(lambda: control_values(browser, "aggregate") == ["iqr"], what="back to the median")
    browser.get(server.url + sweep["links"]["compare"])  # the default view again
    wait_for(lambda: chart_lines(browser, "curves"), what="the default view")
    browser.get(view)
    wait_for(
        lambda: (
            control_values(browser, "metric", "axis", "aggregate")
            == ["train_return_post", "wall", "iqr"]
        ),
        what="the view from its address",
    )
    wait_for(lambda: chart_lines(browser, "curves")[:1] == ["maml (n=2)"], what="its curves")
    band = "return document.getElementById('curves').data[1].name"
    assert browser.execute_script(band) == "maml interquartile range"

    ids = ",".join(str(e["id"]) for e in rows)
    assert api.get(f"/ui/compare?ids={ids}").status_code == 200
    # A run of another task is its own group, never pooled with reach's maml; n counts the
    # runs that have a value.
    push = api.post("/experiments", json={"task": "push-v3", **TINY_FIELDS}).json()
    api.post(f"/experiments/{push['id']}/cancel")
    browser.get(f"{server.url}/ui/compare?ids={','.join(map(str, maml))},{push['id']}")
    groups = (
        'return [...document.querySelectorAll("#at-epoch tr[data-arm]")].map(r => r.dataset.arm)'
    )
    wait_for(lambda: browser.execute_script(groups), timeout=30, what="the groups")
    assert browser.execute_script(groups) == ["reach-v3 · maml", "push-v3 · maml"]
    counts = 'return [...document.querySelectorAll("#at-epoch td.n")].map(t => t.textContent)'
    assert browser.execute_script(counts) == ["2 of 2", "0 of 1"]
    malformed = (("ids=a,b", "No experiments"), ("sweep=abc", "No sweep abc"), ("", "No"))
    for query, message in malformed:
        missing = api.get(f"/ui/compare?{query}")
        assert missing.status_code == 404 and message in missing.text, (query, missing.text)
    for query, message in (
        ("ids=999999", "No experiments 999999"),
        (f"ids={ids},999998", "No experiments 999998"),
        ("sweep=999999", "No sweep 999999"),
    ):
        browser.get(f"{server.url}/ui/compare?{query}")
        wait_for(lambda: title_of(browser) == message, timeout=30, what=message)  # noqa: B023


def test_the_runs_table_sorts_and_groups_a_sweep_and_compares_the_selected(server, browser):
    """Two tasks x two arms x two seeds: sorted by final success, grouped by (task, arm)
    with n per group, and two runs of different tasks compared without being pooled."""
    api = httpx.Client(base_url=server.url, timeout=30)
    sweep = finished_sweep(api, ["reach-v3", "push-v3"])
    runs = sweep["experiments"]
    browser.get(server.url + "/")

    def script(code: str, *args):
        return browser.execute_script(code, *args)

    def info() -> str:
        return script("return document.getElementById('page-info').textContent")

    script(
        "const s = document.querySelector('#filters [name=sweep]'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('change'));",
        str(sweep["id"]),
    )
    wait_for(lambda: info().endswith("of 8, newest first"), timeout=30, what="the sweep filter")
    script("document.querySelector('th[data-sort=final_test_success]').click()")
    wait_for(lambda: "by final, highest first" in info(), timeout=30, what="the sort")
    shown = wait_for(
        lambda: (
            len(
                f := script(
                    "return [...document.querySelectorAll('#experiments td.final')]"
                    ".map(t => t.textContent)"
                )
            )
            == 8
            and f
        ),
        timeout=30,
        what="eight rows",
    )
    finals = sorted((e["final_test_success"] for e in runs), reverse=True)
    assert shown == [f"{v:.3f}" for v in finals]

    script(
        "const g = document.querySelector('#filters [name=group_by]'); g.value = 'task arm';"
        "g.dispatchEvent(new Event('change'));"
    )
    cells = (
        "return [...document.querySelectorAll('#groups tr.group')]"
        ".map(r => [...r.children].slice(0, 3).map(c => c.textContent))"
    )
    groups = wait_for(lambda: len(g := script(cells)) == 4 and g, timeout=30, what="the groups")
    expected = sorted([task, arm, "2"] for task, arm in {(e["task"], e["arm"]) for e in runs})
    assert len(expected) == 4 and sorted(groups) == expected
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "runs-table.png"))

    reach, push = (
        next(e["id"] for e in runs if e["task"] == task and e["algorithm"] == "maml")
        for task in ("reach-v3", "push-v3")
    )
    for experiment_id in (reach, push):
        script(f"document.querySelector('input.choose[data-id=\"{experiment_id}\"]').click()")
    assert script("return document.getElementById('selected-count').textContent") == "2 selected"
    # The view is the address: filter, sort, grouping and the ticked runs, then a `where`
    # filter on a spec field and a result; the link opens it again, back undoes the filter.
    view = view_of(browser, leave_out=())
    assert view == {
        "sweep": str(sweep["id"]),
        "group_by": "task arm",
        "sort": "final_test_success",
        "order": "desc",
        "chosen": f"{min(reach, push)},{max(reach, push)}",
    }
    choose_named = (
        "const c = document.querySelector(`#filters [name=${arguments[0]}]`);"
        "c.value = arguments[1]; c.dispatchEvent(new Event('change'))"
    )
    script(choose_named, "where", "task=push-v3; final_test_success>=0")
    wait_for(lambda: info().startswith("1-4 of 4"), timeout=30, what="the where filter")
    groups = wait_for(lambda: len(g := script(cells)) == 2 and g, timeout=30, what="two groups")
    assert {g[0] for g in groups} == {"push-v3"}
    filtered = browser.current_url
    assert parse_qs(urlparse(filtered).query)["where"] == ["task=push-v3", "final_test_success>=0"]
    browser.back()
    wait_for(lambda: info().startswith("1-8 of 8"), timeout=30, what="back to the unfiltered")
    browser.forward()
    wait_for(lambda: info().startswith("1-4 of 4"), timeout=30, what="forward to the filter")
    browser.get(server.url + "/")
    wait_for(lambda: info().endswith("newest first"), timeout=30, what="the default view")
    browser.get(filtered)
    wait_for(lambda: info() == "1-4 of 4, by final, highest first", timeout=30, what="the link")
    assert script("return document.getElementById('selected-count').textContent") == "2 selected"
    script(choose_named, "where", "no_such_field=1")
    wait_for(lambda: "'no_such_field' is neither" in info(), timeout=30, what="the refusal")
    script(choose_named, "where", "")
    wait_for(lambda: info().startswith("1-8 of 8"), timeout=30, what="the filter cleared")
    script("document.getElementById('compare-selected').click()")
    wait_for(lambda: "/ui/compare" in browser.current_url, timeout=30, what="the compare page")
    assert browser.current_url.endswith(f"ids={min(reach, push)},{max(reach, push)}")
    arms = 'return [...document.querySelectorAll("#at-epoch tr[data-arm]")].map(r => r.dataset.arm)'
    wait_for(lambda: script(arms), timeout=30, what="the compared groups")
    assert sorted(script(arms)) == ["push-v3 · maml", "reach-v3 · maml"]

    # An experiment's page leads to its sweep (grid and settings), its siblings and back.
    browser.get(server.url + runs[0]["links"]["page"])
    siblings = "return document.querySelectorAll('#family a.sibling').length"
    wait_for(lambda: script(siblings) == 7, timeout=30, what="the sibling runs")
    family = script("return document.getElementById('family').textContent")
    assert "reach-v3, push-v3 × maml, maml-spsa-delta × seeds 0, 1; epochs 1" in family
    crumbs = script("return document.getElementById('crumbs').textContent")
    assert crumbs == f"all experiments › sweep {sweep['id']} › experiment {runs[0]['id']}"


def test_with_read_auth_the_dashboard_asks_for_a_key_and_shows_the_owner(tmp_path, browser):
    added = metarl("users", "--data-dir", str(tmp_path), "add", "alice", "--role", "submit")
    key = added.stdout.strip().splitlines()[-1]
    server = Server(tmp_path, {"METARL_READ_AUTH": "true"}, serve_args=("--no-workers",))
    server.start()
    try:
        api = httpx.Client(
            base_url=server.url, timeout=30, headers={"Authorization": f"Bearer {key}"}
        )
        made = api.post("/experiments", json={"task": "reach-v3", **TINY_FIELDS}).json()
        browser.get(server.url + "/")

        def fill_key(value: str) -> None:
            wait_for(
                lambda: browser.find_elements(By.ID, "key-input"), timeout=30, what="the key form"
            )
            browser.find_element(By.ID, "key-input").send_keys(value)
            browser.find_element(By.CSS_SELECTOR, "#key-form button").click()

        fill_key("mrl_not-a-key")
        wait_for(
            lambda: (
                "refused"
                in browser.execute_script(
                    "const f = document.getElementById('key-form'); return f ? f.textContent : '';"
                )
            ),
            timeout=30,
            what="the refusal",
        )
        fill_key(key)
        owner = f'tr[data-id="{made["id"]}"] .owner'
        wait_for(
            lambda: (
                browser.execute_script(
                    "const e = document.querySelector(arguments[0]); return e && e.textContent;",
                    owner,
                )
                == "alice"
            ),
            timeout=30,
            what="the owner in the table",
        )
        # The curve came with the key (an <img> cannot send one): a blob of the plot.
        wait_for(
            lambda: browser.execute_script(
                "return document.getElementById('curve').src"
            ).startswith("blob:"),
            timeout=30,
            what="the curve",
        )
        # One script call: the table is re-rendered every 2 s.
        browser.execute_script(
            "document.querySelector(arguments[0]).click()", f'tr[data-id="{made["id"]}"] .cancel'
        )
        wait_for(
            lambda: api.get(f"/experiments/{made['id']}").json()["status"] == "cancelled",
            timeout=30,
            what="the cancel, sent with the key",
        )
        assert browser.execute_script("return sessionStorage.getItem('metarl-key')") == key
        assert httpx.get(server.url + "/experiments").status_code == 401
        # A revoked key is refused by the running server at once; no key is in its log.
        assert metarl("users", "--data-dir", str(tmp_path), "revoke", "alice").returncode == 0
        assert api.get("/experiments").status_code == 401
        assert key not in server.log.read_text()
        ARTIFACTS.mkdir(exist_ok=True)
        browser.save_screenshot(str(ARTIFACTS / "dashboard-key.png"))
    finally:
        server.stop()


ATTACK = """<!doctype html><meta charset="utf-8"><title>another site</title>
<form id="f" method="post" enctype="text/plain" action="{target}/experiments">
<input name='{{"task": "reach-v3", "epochs": 1, "x": "' value='"}}'></form>
<script>
fetch("{target}/experiments", {{method: "POST", mode: "no-cors", body: '{{"task": "reach-v3"}}',
  headers: {{"Content-Type": "text/plain"}}}}).finally(() => document.getElementById("f").submit());
</script>"""


def test_a_page_of_another_origin_cannot_write_through_the_browser(tmp_path, browser):
    """With no keys (loopback, auth off) a write needs only the request: a page of another
    origin makes the browser send one, as a no-cors fetch and as a form. Both get 403."""
    import http.server
    import threading

    server = Server(tmp_path, serve_args=("--no-workers",)).start()
    page = ATTACK.format(target=server.url).encode()

    class Attack(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(page)

        def log_message(self, *args) -> None:
            pass

    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Attack)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    try:
        api = httpx.Client(base_url=server.url, timeout=30)
        assert api.post("/experiments", json={"task": "reach-v3", **TINY_FIELDS}).status_code == 201
        # localhost, not 127.0.0.1: another origin, as another site would be.
        browser.get(f"http://localhost:{other.server_port}/attack.html")
        wait_for(
            lambda: "another origin" in browser.page_source, timeout=30, what="the form's answer"
        )
        assert api.get("/experiments").json()["total"] == 1
    finally:
        other.shutdown()
        server.stop()


def test_the_api_docs_render_from_the_services_own_files(server, browser):
    """Swagger UI and ReDoc with every script and style from the service (no CDN, a strict
    CSP): what a machine without internet sees."""

    def script(code: str):
        return browser.execute_script(code)

    def fetched_elsewhere() -> list[list[str]]:
        # [address, what fetched it] of every resource from another origin but an image:
        # ReDoc's sidebar asks cdn.redoc.ly for its logo, which the CSP's img-src refuses.
        return [
            entry
            for entry in script(
                "return performance.getEntriesByType('resource')"
                ".map(e => [e.name, e.initiatorType])"
            )
            if not entry[0].startswith(server.url) and entry[1] != "img"
        ]

    browser.get(server.url + "/docs")
    operations = "return document.querySelectorAll('.opblock').length"
    wait_for(lambda: script(operations) > 10, timeout=60, what="Swagger UI's operations")
    assert fetched_elsewhere() == []
    assert "/experiment-groups" in script("return document.body.textContent")
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "docs.png"))

    browser.get(server.url + "/redoc")
    rendered = "return !!document.querySelector('redoc h1') && document.body.textContent"
    text = wait_for(lambda: script(rendered), timeout=60, what="ReDoc's page")
    assert "metarl" in text and "/experiment-groups" in text
    assert fetched_elsewhere() == []
    browser.save_screenshot(str(ARTIFACTS / "redoc.png"))


def test_no_page_logs_an_error_in_the_console(server, browser):
    """Every page of the service, opened in Chromium: nothing refused by the CSP, no
    missing file (the icon included), no script error."""
    api = httpx.Client(base_url=server.url, timeout=30)
    weighted = {"algorithm": "maml-spsa-delta", "weighting": {"kind": "tilted", "by": "task"}}
    spec = {"task": "reach-v3", **TINY_FIELDS, **weighted}
    created = api.post("/experiments", json=spec).json()
    pages = ["/", created["links"]["page"], f"/ui/compare?ids={created['id']}", "/docs", "/redoc"]
    browser.get_log("browser")  # what earlier tests left
    for page in pages:
        browser.get(server.url + page)
        time.sleep(3)  # the page's scripts run and fetch
        errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == [], (page, errors)
        if page == created["links"]["page"]:  # the weighting's long JSON wraps in its cell
            wide, seen = browser.execute_script(
                "return [document.documentElement.scrollWidth, window.innerWidth]"
            )
            assert wide <= seen, (wide, seen)
    assert api.get("/favicon.ico").headers["content-type"] == "image/png"


def test_the_experiment_page_shows_its_scores_and_edits_its_labels(server, browser):
    """A finished run's page: best and final success in the header; a name, tags and a note
    typed into the page are saved (PATCH) and are there after a reload; a bad tag is
    refused beside the form and changes nothing."""
    api = httpx.Client(base_url=server.url, timeout=30)
    # Ahead of what earlier tests left queued (a sweep of 231 runs).
    created = api.post(
        "/experiments", json={"task": "reach-v3", **TINY_FIELDS}, params={"priority": 100}
    ).json()
    done = wait_for(
        lambda: (
            (e := api.get(f"/experiments/{created['id']}").json())["status"] == "succeeded" and e
        ),
        what="the run",
    )
    browser.get(server.url + created["links"]["page"])
    scores = wait_for(
        lambda: browser.execute_script("return document.getElementById('scores').textContent"),
        what="the scores",
    )
    assert f"final {done['final_test_success']:.3f}" in scores, scores

    def fill(field: str, text: str) -> None:
        browser.execute_script(
            "const e = document.getElementById(arguments[0]); e.focus(); e.value = arguments[1];",
            field,
            text,
        )

    def saved() -> str:
        browser.execute_script("document.querySelector('#labels button').click()")
        return wait_for(
            lambda: browser.execute_script(
                "return document.getElementById('label-result').textContent"
            ),
            what="the answer to save",
        )

    fill("label-name", "from the page")
    fill("label-tags", "page, edited")
    fill("label-note", "a note typed into the page")
    assert saved() == "saved"
    stored = api.get(f"/experiments/{created['id']}").json()
    assert (stored["name"], stored["tags"], stored["note"]) == (
        "from the page",
        ["page", "edited"],
        "a note typed into the page",
    )
    browser.refresh()
    note = wait_for(
        lambda: browser.execute_script("return document.getElementById('label-note').value"),
        what="the note after a reload",
    )
    assert note == "a note typed into the page"
    fill("label-tags", "no spaces allowed")
    assert saved().startswith("refused (422)")
    assert api.get(f"/experiments/{created['id']}").json()["tags"] == ["page", "edited"]
