"""The ``tma`` command line: dispatches to each service's own CLI."""
