"""The browser's files beyond viser: the teleop page (``teleop.html``, ``teleop.js``, ``teleop.css``).

A package only so that the files install with followme and are found beside it
(``app.ui.gateway.assets_folder``); nothing here is Python. Everything the page needs is in these
files: no CDN, font or script is fetched, so it works on a field network with no internet.
"""
