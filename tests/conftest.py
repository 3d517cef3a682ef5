"""Test-wide settings: under CI, Hypothesis draws the same examples every run (a failure
found locally is kept as an explicit ``@example``; CI must not hunt for new ones at random)."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
