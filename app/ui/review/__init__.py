"""The session review UI (``followme review``): library, player, plots, events, metrics, labels,
downloads and compare, each in its own module, assembled by :mod:`app.ui.review.server`."""
