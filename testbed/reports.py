"""Human-readable reports kept in a recording, beside its data."""

from __future__ import annotations

import rerun as rr

#: Under ``/meta/report`` go texts for people (tables with wall-clock times among them):
#: ``testbed diff`` and ``--verify`` do not compare them.
REPORT = "meta/report"


def log_report(recorder, markdown: str, name: str = "table") -> None:
    recorder.static(f"{REPORT}/{name}", rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))
