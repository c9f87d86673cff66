"""The LIGGGHTS engine: build, locate, run and parse."""
