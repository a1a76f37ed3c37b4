"""The three pages in a real browser: headless Chromium loads them without console errors
and every chart image decodes (the page's script counts them into ``data-charts-loaded``).

Skipped when Chromium is not installed (``.ci/run`` installs Debian's ``chromium``).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from datetime import date
from pathlib import Path

import pytest
from test_reports import TODAY, build_store, parse

from trainer.progress.dashboard import write_dashboard
from trainer.progress.progress_page import write_progress_report
from trainer.progress.session_page import write_session_report
from trainer.progress.store import ProgressStore

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)"
)
# Console messages, as Chromium logs them with --enable-logging=stderr:
# "[...:INFO:CONSOLE:5] "message", source: file:///... (5)" (older: "CONSOLE(5)").
CONSOLE = re.compile(r":CONSOLE[:(]\d*\)?\] (.*)")
LOADED = re.compile(r'data-charts-loaded="(\d+)"')
EXPECTED = re.compile(r'data-charts-expected="(\d+)"')
TIMEOUT_S = 60


def _start(page: Path, profile: Path) -> subprocess.Popen[str]:
    assert CHROMIUM is not None
    argv = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--enable-logging=stderr",
        "--v=0",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=5000",
        "--dump-dom",
        page.resolve().as_uri(),
    ]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def load_all(pages: dict[str, Path], tmp: Path) -> dict[str, tuple[str, list[str]]]:
    """Each page's DOM after load and its console messages (the browsers run side by side)."""
    running = {name: _start(path, tmp / f"profile-{name}") for name, path in pages.items()}
    out: dict[str, tuple[str, list[str]]] = {}
    for name, proc in running.items():
        try:
            dom, log = proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            pytest.fail(f"chromium took over {TIMEOUT_S} s on the {name} page")
        assert proc.returncode == 0, f"chromium failed on the {name} page:\n{log[-2000:]}"
        out[name] = (dom, [m.group(1) for m in CONSOLE.finditer(log)])
    return out


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("browser")
    ids = build_store(root / "data")
    out = root / "out"
    with ProgressStore.open(root / "data") as store:
        made = {
            "session": write_session_report(store, ids["kim-4"], out),
            "progress": write_progress_report(store, "Kim", out, weeks=2, today=TODAY),
            "dashboard": write_dashboard(store, out, week="2024-W19", today=date(2024, 5, 12)),
        }
    # A spoilt copy shows that the checks below can fail: an image gone, and a script
    # slipped into the page (the page's security policy refuses it, and says so).
    spoilt = shutil.copytree(made["session"].parent, root / "spoilt")
    (spoilt / "limbs.png").unlink()
    page = spoilt / "index.html"
    page.write_text(page.read_text().replace("<main>", "<main><script>document.title='x'</script>"))
    made["spoilt"] = page
    return made


def test_pages_load_cleanly_with_every_chart(pages: dict[str, Path], tmp_path: Path) -> None:
    results = load_all(pages, tmp_path)
    for name in ("session", "progress", "dashboard"):
        dom, console = results[name]
        images = len(parse(pages[name]).images)
        assert images >= 3, name
        assert console == [], f"{name}: console messages {console}"
        assert LOADED.search(dom) is not None, f"{name}: the page's load script did not run"
        assert int(LOADED.search(dom).group(1)) == images, name  # type: ignore[union-attr]
        assert int(EXPECTED.search(dom).group(1)) == images, name  # type: ignore[union-attr]

    dom, console = results["spoilt"]
    loaded = int(LOADED.search(dom).group(1))  # type: ignore[union-attr]
    assert loaded == int(EXPECTED.search(dom).group(1)) - 1  # type: ignore[union-attr]
    assert any("Content Security Policy" in m for m in console), console
    assert "<title>x</title>" not in dom
