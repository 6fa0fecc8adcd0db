"""An mkdocs hook: the site is laid out as the repository is.

mkdocs takes its pages from ``docs/`` only, so a page there that links to
``../drivers/pa10_can/README.md``, or a driver's README that links to ``../../docs/notes.md``,
would be a link out of the site. Here every file of ``docs/`` keeps its repository path
(``docs/method.md``), and the repository's own Markdown pages outside it (``README.md``,
``CHANGELOG.md``, each driver's README, the CAN protocol, the Foxglove layout's README, the
benches' README) are added
at theirs. A relative link then means the same on a forge and in the site, and ``--strict`` checks
every one of them.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

# the repository's pages outside docs/ that belong to the site (globs from the repository's top)
PAGES = ("README.md", "CHANGELOG.md", "drivers/*/README.md", "drivers/pa10_can/PROTOCOL.md",
         "config/foxglove/README.md", "bench/README.md")


def on_files(files: Files, config) -> Files:
    root = Path(config.config_file_path).resolve().parent
    docs = Path(config.docs_dir).resolve().relative_to(root).as_posix()
    docs_dir = Path(config.docs_dir).resolve()
    laid = Files([])
    for f in files:
        if f.abs_src_path is None or not Path(f.abs_src_path).resolve().is_relative_to(docs_dir):
            laid.append(f)  # the theme's own files, as they are
        elif not f.inclusion.is_excluded():
            laid.append(File(f"{docs}/{f.src_uri}", str(root), config.site_dir,
                             config.use_directory_urls))
    for pattern in PAGES:
        for path in sorted(root.glob(pattern)):
            laid.append(File(path.relative_to(root).as_posix(), str(root), config.site_dir,
                             config.use_directory_urls))
    return laid
