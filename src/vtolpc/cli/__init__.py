"""The ``vtolpc`` command line: one module per command, registered in :mod:`vtolpc.cli.app`.

Commands: :mod:`~vtolpc.cli.simulate`, :mod:`~vtolpc.cli.compare_laws`, :mod:`~vtolpc.cli.figure3`,
:mod:`~vtolpc.cli.scenarios`, :mod:`~vtolpc.cli.bench`, :mod:`~vtolpc.cli.compare` (``compare`` and
``controllers``) and :mod:`~vtolpc.cli.verify`. Shared: :mod:`~vtolpc.cli.errors` (exit codes and
the one-line error), :mod:`~vtolpc.cli.options` (options declared once), :mod:`~vtolpc.cli.checks`
(input checks), :mod:`~vtolpc.cli.laws` (position-law options), :mod:`~vtolpc.cli.meta` (run
metadata), :mod:`~vtolpc.cli.output` and :mod:`~vtolpc.cli.listing` (what is printed). The
console script is :func:`vtolpc.cli.main.main`.
"""
