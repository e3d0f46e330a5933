"""Reviewing recorded sessions, without a UI: the library of a folder, one session prepared for the
player (:mod:`app.review.session`), exports (CSV, figures) and the comparison of two sessions.
``app.ui.review`` puts them in the browser; ``followme review`` serves it."""
