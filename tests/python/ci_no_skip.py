"""A pytest plugin: in CI (``CI`` set to ``true``, ``1`` or ``yes``) a skipped test fails the run,
so that a missing package or file cannot hide behind a skip (loaded by ``conftest.py``)."""

import os


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def pytest_sessionfinish(session, exitstatus):
    if not _in_ci():
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = reporter.stats.get("skipped", []) if reporter is not None else []
    if skipped:
        names = ", ".join(r.nodeid for r in skipped[:10])
        print(f"\nci_no_skip: {len(skipped)} test(s) skipped in CI ({names}): a skip is a failure here")
        session.exitstatus = 1
