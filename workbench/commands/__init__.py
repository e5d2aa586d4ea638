"""One module per `workbench` verb: a tyro dataclass of its flags and a `run(args)` function."""
