"""Running work: the local and Ray execution backends, clean shutdown, provenance of outputs."""
