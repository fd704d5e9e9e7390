"""index.html in a real headless Chromium: rank order, sortable columns, tabs, the chart, no injected script.

The screenshot goes to $SOFTPROP_ARTIFACTS (CI sets it and keeps the folder) or a new temporary
folder; its path is printed. The test skips only where Chromium or its driver is not installed,
and fails instead when SOFTPROP_REQUIRE_BROWSER is set (as .ci/run does).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from leaderboard.board_builders import CURRENT, fake_entry

from softprop_data.leaderboard.render import write_board

SCRIPT = "<script>alert(1)</script>"


def _browser_paths() -> tuple[str, str]:
    browser = next((found for name in ("chromium", "chromium-browser") if (found := shutil.which(name))), None)
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        reason = (
            "Chromium or chromedriver is not installed (Debian: apt-get install chromium chromium-driver, "
            "which scripts/install-system-deps runs as root)"
        )
        if os.environ.get("SOFTPROP_REQUIRE_BROWSER"):
            pytest.fail(reason)
        pytest.skip(reason)
    return browser, driver


@pytest.fixture(scope="module")
def driver() -> Iterator[Any]:
    browser, driver_path = _browser_paths()
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install '.[test]')")
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(argument)
    options.add_argument("--window-size=1200,1000")
    session = webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=driver_path))
    yield session
    session.quit()


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("site")
    entries = [
        fake_entry("zeta", 2.0),
        fake_entry("alpha", 5.0),
        fake_entry(SCRIPT, 9.0, description=SCRIPT),
        fake_entry("knn", 4.0, dataset="balloon", fingerprint="b" * 64),
        # a whole body, charged by the plain metric for its hidden side, and a sheet: 1.1 ranks by visible Hausdorff
        fake_entry("body", 6.0, version=CURRENT, floor=1.0, board_floor=1.5, visible=2.0),
        fake_entry("sheet", 3.0, version=CURRENT, floor=1.0, board_floor=1.5, visible=3.0),
    ]
    write_board(entries, folder)
    return folder / "index.html"


def _methods(driver: Any, board: int) -> list[str]:
    from selenium.webdriver.common.by import By

    cells = driver.find_elements(By.CSS_SELECTOR, f"#board-{board} table.ranking tbody td.method")
    return [cell.text for cell in cells]


def _artifacts() -> Path:
    configured = os.environ.get("SOFTPROP_ARTIFACTS")
    folder = Path(configured) if configured else Path(tempfile.mkdtemp(prefix="softprop-artifacts-"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def test_the_page_shows_ranked_rows_sorts_on_click_switches_tabs_and_draws_the_chart(driver: Any, page: Path) -> None:
    from selenium.common.exceptions import NoAlertPresentException
    from selenium.webdriver.common.by import By

    driver.get(page.as_uri())
    with pytest.raises(NoAlertPresentException):
        driver.switch_to.alert.text  # noqa: B018 - a submitter's <script> must never run
    # the 1.1 board first, by visible Hausdorff, then the 1.0 boards by dataset name (balloon, toy), by plain
    assert driver.find_element(By.ID, "board-0").is_displayed() and _methods(driver, 0) == ["body", "sheet"]
    ranking_header = driver.find_element(By.XPATH, '//*[@id="board-0"]//table[@class="ranking"]//th[4]')
    assert ranking_header.text == "Visible Hausdorff mean (mm)"
    bars = [bar.size["width"] for bar in driver.find_elements(By.CSS_SELECTOR, "#board-0 svg.chart rect.bar")]
    assert len(bars) == 2 and bars == sorted(bars)  # the chart draws what the board ranks by
    floor = driver.find_element(By.CSS_SELECTOR, "#board-0 table.ranking tfoot tr.floor")
    assert "floor (oracle, not ranked)" in floor.text
    driver.find_element(By.XPATH, '//*[@id="board-0"]//table[@class="ranking"]//th[1]/button').click()  # descending
    assert _methods(driver, 0) == ["sheet", "body"]  # sorting moves entries only: the floor stays in the footer
    last = driver.find_elements(By.CSS_SELECTOR, "#board-0 table.ranking tr")[-1]
    assert last.get_attribute("class") == "floor"
    toy = 2
    driver.find_element(By.CSS_SELECTOR, f'nav.tabs button[data-board="{toy}"]').click()
    assert driver.find_element(By.ID, f"board-{toy}").is_displayed()
    assert not driver.find_element(By.ID, "board-0").is_displayed()
    assert _methods(driver, toy) == ["zeta", "alpha", SCRIPT]

    method_header = driver.find_element(By.XPATH, f'//*[@id="board-{toy}"]//table[@class="ranking"]//th[2]/button')
    method_header.click()
    assert _methods(driver, toy) == sorted(["zeta", "alpha", SCRIPT])
    method_header.click()
    assert _methods(driver, toy) == sorted(["zeta", "alpha", SCRIPT], reverse=True)

    bars = driver.find_elements(By.CSS_SELECTOR, f"#board-{toy} svg.chart rect.bar")
    widths = [bar.size["width"] for bar in bars]
    assert len(bars) == 3 and all(width > 0 for width in widths) and widths == sorted(widths)
    assert len(driver.find_elements(By.CSS_SELECTOR, f"#board-{toy} svg.chart circle.median")) == 3
    assert len(driver.find_elements(By.CSS_SELECTOR, f"#board-{toy} svg.chart line.p95")) == 3

    screenshot = _artifacts() / "leaderboard.png"
    assert driver.save_screenshot(str(screenshot))
    assert screenshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"leaderboard screenshot: {screenshot}")
