"""Synthetic raw datasets in the real raw formats, for tests and the demo (``mvitac synth``)."""
