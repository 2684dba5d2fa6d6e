"""Check the built documentation: every internal link resolves, and pages load in headless Chromium
without a console error or a request that leaves the site.

    .venv/bin/python docs/check_site.py [docs/_build/html]

1. Every ``href``/``src`` of every built HTML page that is not external (http:, https:, mailto:) must
   name an existing file, and a ``#fragment`` an ``id`` in the target page (broken internal links).
2. The index page and one page of each kind (a user-guide page, the CLI and config references, an
   API page, a gallery example) are loaded in Debian's headless ``chromium`` over the DevTools
   protocol (``tests/chromium_cdp.py``, as the report's browser test does): any console error,
   uncaught exception or error log entry fails, and so does any request other than ``file:`` or
   ``data:`` (the site works offline). Without chromium this step fails under ``CI=true`` and is
   skipped with a message otherwise.

Exit status 0 when all is well, 1 with one line per problem.
"""

from __future__ import annotations

import html.parser
import os
import sys
from pathlib import Path
from urllib.parse import unquote, urldefrag, urlparse

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

PAGES = ("index.html", "getting-started.html", "cli.html", "configuration.html", "api/sweep.html",
         "auto_examples/plot_project_coefficients.html", "performance.html")


class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name == "id" and value:
                self.ids.add(value)
            elif name in ("href", "src") and value and tag in ("a", "img", "link", "script"):
                self.links.append(value)


def _parse(path: Path) -> _Links:
    parser = _Links()
    parser.feed(path.read_text(encoding="utf-8", errors="replace"))
    return parser


def broken_links(site: Path) -> list[str]:
    problems, parsed = [], {}
    for page in sorted(site.rglob("*.html")):
        parsed[page] = _parse(page)
    for page, doc in parsed.items():
        for link in doc.links:
            scheme = urlparse(link).scheme
            if scheme in ("http", "https", "mailto", "data", "javascript"):
                continue
            target, fragment = urldefrag(link)
            target = urlparse(target).path  # drop ?v=... cache busters
            target_path = (page.parent / unquote(target)).resolve() if target else page
            if target_path.is_dir():
                target_path = target_path / "index.html"
            if not target_path.exists():
                problems.append(f"{page.relative_to(site)}: broken link {link!r}")
                continue
            if fragment and target_path.suffix == ".html":
                ids = parsed[target_path].ids if target_path in parsed else _parse(target_path).ids
                if unquote(fragment) not in ids:
                    problems.append(f"{page.relative_to(site)}: link {link!r}: no id {fragment!r} in the target")
    return problems


def browser_problems(site: Path) -> list[str]:
    from chromium_cdp import Page, chromium_binary

    if chromium_binary() is None:
        if os.environ.get("CI", "").lower() == "true":
            return ["no chromium on PATH (CI=true): install it (Debian: apt-get install chromium)"]
        print("check_site: chromium not found; the browser check is skipped (Debian: apt-get install chromium)",
              file=sys.stderr)
        return []
    problems = []
    with Page() as page:
        for name in PAGES:
            path = site / name
            if not path.exists():
                problems.append(f"{name}: page missing")
                continue
            page.events.clear()
            page.open(path)
            page.wait_for("document.readyState === 'complete'")
            for error in page.console_errors():
                problems.append(f"{name}: console error: {error}")
            for url in page.requested_urls():
                if not url.startswith(("file:", "data:")):
                    problems.append(f"{name}: request leaves the site: {url}")
    return problems


def main(argv: list[str]) -> int:
    site = Path(argv[1] if len(argv) > 1 else ROOT / "docs" / "_build" / "html").resolve()
    if not (site / "index.html").exists():
        print(f"check_site: {site}/index.html not found; build the docs first (bash run.sh docs)", file=sys.stderr)
        return 1
    problems = broken_links(site) + browser_problems(site)
    for p in problems:
        print(f"check_site: {p}", file=sys.stderr)
    pages = len(list(site.rglob("*.html")))
    print(f"check_site: {pages} pages, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
