"""Independent references the tests compare against (finite elements, 40-digit mpmath), importable as
``from reference import fem, mp_reference`` (the tests folder is on sys.path, as for ``arms``)."""
