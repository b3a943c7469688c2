"""Reporting: annotated video and the one-page report (outside the flight core)."""
