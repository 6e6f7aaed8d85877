"""The mission files shipped with uav-soil (package data: ``*.toml`` here and below).

Listed and copied out by ``uav-soil missions``; ``uav-soil fly --mission NAME`` resolves a bare
name (``paper-low-visibility``) or the checkout-style path ``missions/NAME.toml`` here.
"""
