"""Real hardware over pyserial: the UWB radios' output formats, the serial drivers that turn them into
the loop's per-radio readings, the chair's motor controller, and emulators of each on a
pseudo-terminal (so the app and the tests run against real serial I/O)."""
