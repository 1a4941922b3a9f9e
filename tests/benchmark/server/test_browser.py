"""The leaderboard page in a real browser (Playwright driving Debian's chromium)."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest

from benchmark.server import admin
from tests.benchmark.server.conftest import (
    LiveServer,
    make_settings,
    prepare,
    results_for,
    variant,
)
from tests.conftest import need

CHROMIUM = "/usr/bin/chromium"
ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.slow
def test_leaderboard_page_sorts_and_shows_a_submitted_entry(bench_data, tmp_path,
                                                            reference_submission):
    need("chromium")
    from playwright.sync_api import sync_playwright

    settings = make_settings(bench_data, tmp_path / "state", f"sqlite:///{tmp_path / 'b.db'}")
    prep = prepare(settings)
    seeded = admin.seed_baselines(prep["db"], settings,
                                  results_for(bench_data, tmp_path / "results.json"), "test")
    assert not seeded["refused"]
    n = len(json.loads((ROOT / "baselines" / "results.json").read_text())["methods"])
    live = LiveServer(settings, tmp_path)
    live.start()
    try:
        r = httpx.post(f"{live.url}/api/submissions",
                       params={"phase": "test", "paper_url": "https://example.org/paper"},
                       content=variant(reference_submission, tmp_path, 2,
                                       method="browser-method").read_bytes(),
                       headers={"Authorization": f"Bearer {prep['tokens']['bob']}"}, timeout=60)
        assert r.status_code == 201
        assert live.worker("--exit-when-idle").wait(timeout=120) == 0
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=[
                "--headless", "--no-sandbox", "--disable-gpu"])
            page = browser.new_page()
            page.goto(f"{live.url}/leaderboard?phase=test&protocol=offline")
            rows = page.locator("#leaderboard tbody tr")
            assert rows.count() == n + 1  # the committed baselines + the submission
            first = rows.nth(0)
            assert "browser-method" in first.locator("td.method").inner_text()  # best MPJPE
            assert first.get_attribute("class") == "method"
            assert first.locator("a", has_text="paper").get_attribute("href") == \
                "https://example.org/paper"
            assert page.locator("svg.chart rect.baseline").count() == n

            def column(key):
                cells = page.locator(f'#leaderboard tbody td[data-key="{key}"]').all_inner_texts()
                return [float(c) for c in cells if c not in ("–", "")]

            page.click('th a[data-key="foot_slide_cm"]')
            page.wait_for_url("**sort=foot_slide_cm**")
            asc = column("foot_slide_cm")
            # the synthetic data glides rigidly: no planted step, so no foot slide ("–"),
            # and the entry sorts after the baselines whichever the order
            assert len(asc) == n and asc == sorted(asc)
            last = page.locator("#leaderboard tbody tr").nth(n)
            assert "browser-method" in last.locator("td.method").inner_text()
            assert last.locator('td[data-key="foot_slide_cm"]').inner_text() == "–"
            page.click('th a[data-key="foot_slide_cm"]')  # again: descending
            page.wait_for_url("**order=desc**")
            desc = column("foot_slide_cm")
            assert desc == sorted(desc, reverse=True) and desc != asc
            assert "browser-method" in page.locator("#leaderboard").inner_text()
            page.screenshot(path=str(tmp_path / "leaderboard.png"), full_page=True)
            browser.close()
    finally:
        live.stop()
        prep["db"].dispose()
