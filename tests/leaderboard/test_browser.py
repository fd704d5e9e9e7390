"""index.html in a real headless Chromium, opened from a file:// URL as a visitor opens it.

Rank order, sortable columns, tabs, the chart, no injected script; the current (v3) boards first and
legacy after them; every v3 entry's viewer draws points, turns when dragged, zooms with the wheel and
switches between truth and prediction; the console shows no error; and the published
leaderboard/index.html opens on a v3 board whose every entry draws its frames. The screenshots go to
$SOFTPROP_ARTIFACTS (CI sets it and keeps the folder) or a new temporary folder; their paths are
printed. The tests skip only where Chromium or its driver is not installed, and fail instead when
SOFTPROP_REQUIRE_BROWSER is set (as .ci/run does).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from leaderboard.board_builders import CURRENT, LEGACY, V3_TOY, fake_entry, fake_viewer

from softprop_data.leaderboard.render import write_board

SCRIPT = "<script>alert(1)</script>"
INTERP, COMPOSE, BALLOON = "a" * 64, "b" * 64, "e" * 64  # the split sha256 of each v3 board
_COUNT_POINTS = """
const canvas = arguments[0], data = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
let drawn = 0;
for (let i = 0; i < data.length; i += 4) { if (data[i] !== 255 || data[i + 1] !== 255 || data[i + 2] !== 255) drawn++; }
return drawn;
"""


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
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    session = webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=driver_path))
    yield session
    session.quit()


def _v3(method: str, visible: float, split_sha: str, **extra: Any) -> Any:
    split = {INTERP: "toy-v3-interp", COMPOSE: "toy-v3-compose"}.get(split_sha, "balloon-v3-interp")
    where = dict(V3_TOY, split=split, split_sha=split_sha)
    if split_sha == BALLOON:
        where.update(dataset="sim-balloon-seed31", fingerprint="4" * 64)
    viewer = fake_viewer(2.0 * visible, seed=len(method))
    return fake_entry(method, visible, board_floor=1.5, viewer=viewer, **where, **extra)


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("site")
    entries = [
        # the current benchmark: two toy-v3 boards and a balloon-v3 one, every entry with its frames
        _v3("rest", 60.0, INTERP, reference=True),
        _v3("knn", 90.0, INTERP, reference=True),
        _v3(SCRIPT, 40.0, INTERP, description=SCRIPT),
        _v3("knn", 100.0, COMPOSE, reference=True),
        _v3("rest", 12.0, BALLOON, reference=True),
        _v3("knn", 20.0, BALLOON),  # anyone may call a method knn: it is no reference row
        # v2, then the legacy 1.0 boards (by dataset name: balloon, toy), then a board of no preset
        fake_entry(
            "knn", 30.0, dataset="sim-toy-seed22", fingerprint="2" * 64, split="toy-v2-official", version=CURRENT
        ),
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


def _board(driver: Any, title: str) -> str:
    """The data-board of the section whose title starts with ``title``."""
    from selenium.webdriver.common.by import By

    for section in driver.find_elements(By.CSS_SELECTOR, "section.board"):
        if section.get_attribute("aria-label").startswith(title):
            return str(section.get_attribute("data-board"))
    raise AssertionError(f"no board {title!r}")


def _methods(driver: Any, board: str) -> list[str]:
    from selenium.webdriver.common.by import By

    cells = driver.find_elements(By.CSS_SELECTOR, f"#board-{board} table.ranking tbody td.method")
    return [str(cell.get_attribute("data-value")) for cell in cells]


def _artifacts() -> Path:
    configured = os.environ.get("SOFTPROP_ARTIFACTS")
    folder = Path(configured) if configured else Path(tempfile.mkdtemp(prefix="softprop-artifacts-"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _open(driver: Any, page: Path) -> None:
    driver.get(page.as_uri())
    driver.get_log("browser")  # only what this visit logs counts


def _no_console_errors(driver: Any) -> None:
    errors = [entry for entry in driver.get_log("browser") if entry["level"] in ("SEVERE", "ERROR")]
    assert errors == []


def _show(driver: Any, board: str) -> None:
    from selenium.webdriver.common.by import By

    tab = driver.find_element(By.CSS_SELECTOR, f'nav.tabs button[data-board="{board}"]')
    driver.execute_script("arguments[0].scrollIntoView()", tab)
    if not tab.is_displayed():  # a legacy board: unfold the legacy heading first, as a visitor does
        driver.find_element(By.CSS_SELECTOR, "nav.tabs details.group summary").click()
    tab.click()
    assert driver.find_element(By.ID, f"board-{board}").is_displayed()


def test_the_page_shows_ranked_rows_sorts_on_click_switches_tabs_and_draws_the_chart(driver: Any, page: Path) -> None:
    from selenium.common.exceptions import NoAlertPresentException
    from selenium.webdriver.common.by import By

    _open(driver, page)
    with pytest.raises(NoAlertPresentException):
        driver.switch_to.alert.text  # noqa: B018 - a submitter's <script> must never run
    other = _board(driver, f"toy / toy-session-0 · {CURRENT}")  # 1.1 ranks by visible Hausdorff, 1.0 by plain
    _show(driver, other)
    assert _methods(driver, other) == ["body", "sheet"]
    ranking_header = driver.find_element(By.XPATH, f'//*[@id="board-{other}"]//table[@class="ranking"]//th[4]')
    assert ranking_header.text == "Visible Hausdorff mean (mm)"
    bars = [bar.size["width"] for bar in driver.find_elements(By.CSS_SELECTOR, f"#board-{other} svg.chart rect.bar")]
    assert len(bars) == 2 and bars == sorted(bars)  # the chart draws what the board ranks by
    floor = driver.find_element(By.CSS_SELECTOR, f"#board-{other} table.ranking tfoot tr.floor")
    assert "floor (oracle, not ranked)" in floor.text and "reference" in floor.text
    driver.find_element(By.XPATH, f'//*[@id="board-{other}"]//table[@class="ranking"]//th[1]/button').click()
    assert _methods(driver, other) == ["sheet", "body"]  # sorting moves entries only: the floor stays in the footer
    last = driver.find_elements(By.CSS_SELECTOR, f"#board-{other} table.ranking tr")[-1]
    assert "floor" in str(last.get_attribute("class")).split()
    toy = _board(driver, f"toy / toy-session-0 · {LEGACY}")
    _show(driver, toy)  # a legacy tab, folded at first: clicking it shows its board
    assert not driver.find_element(By.ID, f"board-{other}").is_displayed()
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
    _no_console_errors(driver)


def test_the_page_opens_on_a_v3_board_and_the_legacy_group_comes_after_the_current_ones(
    driver: Any, page: Path
) -> None:
    from selenium.webdriver.common.by import By

    _open(driver, page)
    shown = [section for section in driver.find_elements(By.CSS_SELECTOR, "section.board") if section.is_displayed()]
    assert len(shown) == 1 and shown[0].get_attribute("data-group") == "toy-v3"
    assert shown[0].get_attribute("aria-label").startswith("sim-toy-seed32 / toy-v3-interp")
    assert "New sessions drawn like training" in shown[0].find_element(By.CSS_SELECTOR, "p.tests").text
    groups = [group.get_attribute("data-group") for group in driver.find_elements(By.CSS_SELECTOR, "nav.tabs .group")]
    groups = list(dict.fromkeys(groups))  # legacy's folded buttons sit in a group of their own
    assert groups == ["toy-v3", "balloon-v3", "v2", "legacy", "other"]
    assert not driver.find_element(By.CSS_SELECTOR, "nav.tabs details.group").get_attribute("open")  # folded
    order = [section.get_attribute("data-group") for section in driver.find_elements(By.CSS_SELECTOR, "section.board")]
    assert order.index("legacy") > max(index for index, group in enumerate(order) if group.endswith("-v3"))
    rows = driver.find_elements(By.CSS_SELECTOR, "section.board table.ranking tbody tr")
    marked = {
        (row.find_element(By.CSS_SELECTOR, "td.method").get_attribute("data-value"), row.get_attribute("class"))
        for row in rows
        if row.find_element(By.XPATH, "./ancestor::section").get_attribute("data-group") == "balloon-v3"
    }
    assert marked == {("rest", "entry reference"), ("knn", "entry")}  # marked by the flag, not by the name
    _no_console_errors(driver)


def _canvas_picture(driver: Any, canvas: Any) -> str:
    return str(driver.execute_script("return arguments[0].toDataURL();", canvas))


def test_every_v3_entry_has_a_viewer_that_draws_points_turns_when_dragged_and_switches_clouds(
    driver: Any, page: Path
) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.by import By

    _open(driver, page)
    sections = driver.find_elements(By.CSS_SELECTOR, 'section.board[data-group$="-v3"]')
    assert len(sections) == 3
    for section in sections:
        _show(driver, str(section.get_attribute("data-board")))
        entries = section.find_elements(By.CSS_SELECTOR, "table.ranking tbody tr")
        viewers = section.find_elements(By.CSS_SELECTOR, "figure.viewer canvas")
        assert len(viewers) == len(entries) > 0
        for canvas in viewers:
            assert driver.execute_script(_COUNT_POINTS, canvas) > 500  # points, not just the background
    first = sections[0]
    _show(driver, str(first.get_attribute("data-board")))
    viewer = first.find_element(By.CSS_SELECTOR, "figure.viewer")
    canvas = viewer.find_element(By.TAG_NAME, "canvas")
    driver.execute_script("arguments[0].scrollIntoView()", viewer)
    before = _canvas_picture(driver, canvas)
    ActionChains(driver).click_and_hold(canvas).move_by_offset(60, 25).release().perform()
    turned = _canvas_picture(driver, canvas)
    assert turned != before
    ActionChains(driver).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, -300).perform()
    assert _canvas_picture(driver, canvas) != turned  # the wheel zooms
    both = driver.execute_script(_COUNT_POINTS, canvas)
    viewer.find_element(By.CSS_SELECTOR, 'button[data-show="truth"]').click()
    assert 0 < driver.execute_script(_COUNT_POINTS, canvas) < both
    viewer.find_element(By.CSS_SELECTOR, 'button[data-frame="3"]').click()
    caption = viewer.find_element(By.CSS_SELECTOR, "p.caption").text
    assert "Frame s08/000003, session s08" in caption and "(median)" in caption
    screenshot = _artifacts() / "leaderboard-viewer.png"
    assert viewer.screenshot(str(screenshot))
    print(f"viewer screenshot: {screenshot}")
    _no_console_errors(driver)


def test_the_published_page_opens_on_a_v3_board_and_every_v3_entry_draws_its_frames(driver: Any) -> None:
    from selenium.webdriver.common.by import By

    published = Path(__file__).resolve().parents[2] / "leaderboard" / "index.html"
    _open(driver, published)
    boards = driver.find_elements(By.CSS_SELECTOR, "section.board")
    first = next(section for section in boards if section.is_displayed())
    assert str(first.get_attribute("data-group")).endswith("-v3")
    sections = driver.find_elements(By.CSS_SELECTOR, 'section.board[data-group$="-v3"]')
    assert len(sections) == 6  # interp and compose of toy-v3, balloon-v3 and finger-v3
    for section in sections:
        entries = section.find_elements(By.CSS_SELECTOR, "table.ranking tbody tr")
        canvases = section.find_elements(By.CSS_SELECTOR, "figure.viewer canvas")
        assert len(canvases) == len(entries) > 0, section.get_attribute("aria-label")
        assert all(driver.execute_script(_COUNT_POINTS, canvas) > 500 for canvas in canvases)
    viewer = first.find_element(By.CSS_SELECTOR, "figure.viewer")
    driver.execute_script("arguments[0].scrollIntoView()", viewer)
    screenshot = _artifacts() / "leaderboard-published-viewer.png"
    assert viewer.screenshot(str(screenshot))
    print(f"published viewer screenshot: {screenshot}")
    _no_console_errors(driver)
