"""The published web page in a real headless browser (Debian's chromium, driven by Selenium).

Skipped, saying why, where selenium or the browser is missing; ``.ci/run`` installs both
(``apt-get install chromium chromium-driver``, selenium in the ``test`` extra), so under
``CI=true`` a missing browser fails instead.
"""

import json
import os
import shutil
from pathlib import Path

import pytest

from pagar_bench.publish import publish
from pagar_bench.store import submit
from synthetic_runs import make_record

XSS = "<script>alert(1)</script>"


def _browser_paths():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver") or ("/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").exists() else None)
    return chromium, driver


@pytest.fixture(scope="module")
def browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')")
    from selenium.webdriver.chrome.service import Service

    chromium, driver = _browser_paths()
    if not chromium or not driver:
        why = ("Debian's chromium and chromium-driver are not installed "
               "(apt-get install chromium chromium-driver; .ci/run installs them)")
        if os.environ.get("CI") == "true":  # CI installs them: their absence there is a failure, not a skip
            pytest.fail(why)
        pytest.skip(why)
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    session = webdriver.Chrome(service=Service(driver), options=options)
    yield session
    session.quit()


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    root = tmp_path_factory.mktemp("leaderboard")
    records = [make_record(task, algo, seed, frames=300_000, success=success,
                           protagonist_share=0.5 if algo == "pagar-gail" else 1.0)
               for algo, success in (("pagar-gail", 0.95), ("gail", 0.5), (XSS, 0.25))
               for seed in range(3) for task in ("PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0")]
    (root / "submission.json").write_text(json.dumps(records))
    submit(root / "submission.json", root / "lb")
    data = publish(root / "lb", root / "lb", reps=100)
    return root / "lb" / "index.html", data


def _column(table, index, attribute="data-value"):
    from selenium.webdriver.common.by import By

    return [row.find_elements(By.TAG_NAME, "td")[index].get_attribute(attribute)
            for row in table.find_elements(By.CSS_SELECTOR, "tbody tr")]


def test_page_loads_without_console_errors_and_shows_every_plot(browser, page):
    from selenium.webdriver.common.by import By

    path, data = page
    browser.get(path.as_uri())
    assert browser.title == "pagar-bench leaderboards"
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert errors == []
    images = browser.find_elements(By.CSS_SELECTOR, "figure img")
    expected = sorted(f for f in data["files"] if f.endswith(".png"))
    assert sorted(img.get_attribute("src").split("/lb/")[1] for img in images) == expected
    for img in images:
        assert browser.execute_script("return arguments[0].complete && arguments[0].naturalWidth", img) > 100


def test_clicking_a_heading_sorts_the_table_and_clicking_again_reverses_it(browser, page):
    from selenium.webdriver.common.by import By

    path, _ = page
    browser.get(path.as_uri())
    table = browser.find_element(By.ID, "leaderboard-minigrid-small-10demos")
    headings = table.find_elements(By.CSS_SELECTOR, "thead th button")
    assert _column(table, 1) == ["pagar-gail", "gail", XSS]  # as ranked
    headings[1].click()  # algorithm: alphabetical
    assert _column(table, 1) == sorted(["pagar-gail", "gail", XSS], key=str.lower)
    headings[1].click()
    assert _column(table, 1) == sorted(["pagar-gail", "gail", XSS], key=str.lower, reverse=True)
    headings[3].click()  # IQM success: numeric, ascending first
    values = [float(v) for v in _column(table, 3)]
    assert values == sorted(values) and values[0] == pytest.approx(0.25)
    assert table.find_elements(By.CSS_SELECTOR, "thead th")[3].get_attribute("aria-sort") == "ascending"
    headings[0].click()  # back to rank order
    assert [int(v) for v in _column(table, 0)] == [1, 2, 3]


def test_a_script_in_an_algorithm_name_renders_as_text(browser, page):
    from selenium.webdriver.common.by import By

    path, _ = page
    browser.get(path.as_uri())
    cells = [c for c in browser.find_elements(By.CSS_SELECTOR, "td.algo") if c.text == XSS]
    assert cells, "the submitted name is shown as it was written"
    assert browser.execute_script("return document.scripts.length") == 1  # the page's own, nothing injected
    browser.switch_to.window(browser.current_window_handle)  # raises UnexpectedAlertPresent if alert() ran
    assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
