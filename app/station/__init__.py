"""The browser training station: the real-time session runner, the viser page and a headless browser for tests."""
