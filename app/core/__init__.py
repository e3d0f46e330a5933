"""The real-time core: the 50 Hz loop and everything it owns (clock, radios and base ports, operator
input, arbiter, safety layer, controllers, recorder intake), run in a process of its own by a live
chair (:mod:`app.core.process`). Nothing here imports the UI or the command line."""
