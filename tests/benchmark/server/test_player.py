"""The public sequence player: what it serves, to whom, and never for a hidden split."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from schemas.processed import ProcessedSequence
from tests.conftest import need


def _names(server, split):
    return json.loads((server.data / "splits.json").read_text())[split]


def test_the_player_serves_what_the_download_serves(server):
    h = server.auth("alice")
    name = _names(server, "train")[0]
    api = f"/api/splits/train/sequences/{name}/player"
    assert server.client.get(api).status_code == 401                     # no token
    assert server.client.get(api, headers=h).status_code == 403          # license first
    assert server.client.post("/api/splits/train/license", headers=h).json()["accepted"]
    r = server.client.get(api, headers=h)
    assert r.status_code == 200
    d = r.json()
    seq = ProcessedSequence.load(server.data / "sequences" / f"{name}.npz")
    np.testing.assert_allclose(d["joints"], seq["joints"][:, :22], atol=6e-4)
    np.testing.assert_allclose(d["obj_trans"], seq["obj_trans"], atol=6e-4)
    assert d["contacts"] == seq["contacts"].astype(int).tolist()
    assert d["frames"] == seq.frames and d["mesh"]["edges"]
    page = server.client.get(f"/splits/train/sequences/{name}")
    assert page.status_code == 200 and f"/api/splits/train/sequences/{name}/player" in page.text
    index = server.client.get("/splits/train").text
    assert all(f"/splits/train/sequences/{n}" in index for n in _names(server, "train"))
    assert "/splits/train" in server.client.get("/splits").text
    assert 'href="/splits"' in server.client.get("/leaderboard").text
    # a token without the download scope, and another user without the license
    assert server.client.get(api, headers=server.auth("alex")).status_code == 403
    assert server.client.get(api, headers=server.auth("bob")).status_code == 403


def test_no_page_or_route_plays_a_hidden_sequence(server):
    """The test split is scored in a hidden phase: none of its sequences plays, under
    any split name, with any path trick, even for the admin with the license."""
    for user in ("alice", "root"):
        assert server.client.post("/api/splits/train/license",
                                  headers=server.auth(user)).status_code == 200
    hidden = _names(server, "test")
    assert hidden
    tries = []
    for name in hidden:
        tries += [f"/splits/test/sequences/{name}", f"/api/splits/test/sequences/{name}/player",
                  f"/splits/train/sequences/{name}", f"/api/splits/train/sequences/{name}/player",
                  f"/api/splits/train/sequences/..%2F{name}/player",
                  f"/api/splits/train/sequences/{name}.npz/player",
                  f"/splits/val/sequences/{name}", f"/api/splits/val/sequences/{name}/player"]
    tries += ["/splits/test", "/api/splits/train/sequences/..%2F..%2Fsplits.json/player",
              "/api/splits/train/sequences/%2e%2e/player", "/splits/..%2Ftest"]
    for user in ("alice", "root"):
        for url in tries:
            r = server.client.get(url, headers=server.auth(user))
            assert r.status_code in (403, 404, 422), (url, r.status_code)
            assert not any(n in r.text and '"joints"' in r.text for n in hidden), url
    assert "/splits/test" not in server.client.get("/splits").text
    # nor is a hidden split's sequence listed on a public page
    index = server.client.get("/splits/train").text
    assert not any(f"/sequences/{n}\"" in index for n in hidden)


@pytest.mark.slow
def test_the_player_page_in_the_browser(bench_data, tmp_path):
    """Debian's chromium plays a train sequence: the canvas draws, scrubbing moves it."""
    need("chromium")
    import httpx
    from playwright.sync_api import sync_playwright

    from tests.benchmark.server.conftest import LiveServer, make_settings, prepare
    from tests.conftest import ViewerPage

    settings = make_settings(bench_data, tmp_path / "state", f"sqlite:///{tmp_path / 'b.db'}")
    prep = prepare(settings)
    token = prep["tokens"]["alice"]
    live = LiveServer(settings, tmp_path)
    live.start()
    try:
        assert httpx.post(f"{live.url}/api/splits/train/license",
                          headers={"Authorization": f"Bearer {token}"}).status_code == 200
        name = json.loads((bench_data / "splits.json").read_text())["train"][0]
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=[
                "--headless", "--no-sandbox", "--disable-gpu"])
            page = browser.new_page(viewport={"width": 1000, "height": 760})
            page.goto(f"{live.url}/splits/train")
            page.locator("#sequences a", has_text=name).click()
            assert page.locator("#login").is_visible()          # asks for a token first
            page.fill("#token", token)
            page.click("#use")
            page.wait_for_function("document.getElementById('status').textContent"
                                   ".includes('frames at')", timeout=30_000)
            page.locator("#frame").fill("120")
            page.locator("#frame").dispatch_event("input")
            assert page.locator("#label").inner_text().startswith("frame 120 /")
            page.screenshot(path=str(tmp_path / "player.png"))
            img = ViewerPage.masks(np.asarray(__import__("PIL.Image").Image.open(
                tmp_path / "player.png").convert("RGB")).astype(int))
            assert img["body"].sum() > 300 and img["object"].sum() > 100
            page.click("#play")
            time.sleep(1.0)
            assert not page.locator("#label").inner_text().startswith("frame 120 /")
            browser.close()
    finally:
        live.stop()
