"""Reviewing recorded sessions (issue 7): the library of a folder's sessions, read from summaries."""
