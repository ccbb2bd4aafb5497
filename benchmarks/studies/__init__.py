"""One-off studies: each answered one question; kept so that it can be rerun."""
