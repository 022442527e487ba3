"""The command line's tables: laid out by rich on a terminal, padded text
elsewhere.

rich is optional (the extra ``mrsuspension[cli]``): the library builds every
table's cells as plain strings and never needs it, and a pipe, a log or a
test gets the padded text byte for byte whether rich is installed or not.
Only a person at a terminal gains from rich's layout, which fits the
terminal's width instead of a fixed 120 (or more) characters.
"""

from __future__ import annotations

import sys

#: Widest a table may be measured at when asking for its natural width [characters].
_UNBOUNDED = 100_000


def terminal(stream=None):
    """A rich Console writing to ``stream`` (default: standard output), or
    None when ``stream`` is not a terminal or rich is not installed.

    Parameters
    ----------
    stream : file-like, optional
        Where the table goes.

    Returns
    -------
    rich.console.Console or None
        None means: print the plain text.

    Notes
    -----
    rich is optional (``pip install 'mrsuspension[cli]'``) because nothing
    but this layout uses it: the library computes and formats every cell
    without it, and the padded text it prints instead holds the same
    numbers. A pipe or a log gets that text even with rich installed, so
    what scripts read does not depend on what is installed.
    """
    stream = sys.stdout if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if isatty is None or not isatty():
        return None
    try:
        from rich.console import Console
    except ImportError:  # optional: the padded text is printed instead
        return None
    return Console(file=stream)


def print_comparison(result, console=None, stream=None) -> None:
    """Print a :class:`~mrsuspension.control.comparison.Comparison` as
    ``mrsuspension compare`` does.

    On a terminal with rich, the cells of
    :meth:`~mrsuspension.control.comparison.Comparison.table_cells` as rich
    tables fitting the terminal's width: one table per road with every
    metric column if its cells fit on one line, else one per block of at
    most three metrics (or fewer), a cell's change under its value if needed.
    Then the verdict and the footnote, wrapped to the width. Elsewhere
    :meth:`~mrsuspension.control.comparison.Comparison.table` (120 characters
    a line, byte-identical with or without rich).

    Parameters
    ----------
    result : Comparison
    console : rich.console.Console, optional
        Print through this console (default: :func:`terminal` of ``stream``).
    stream : file-like, optional
        Standard output by default.
    """
    console = terminal(stream) if console is None else console
    if console is None:
        print(result.table(), file=sys.stdout if stream is None else stream)
        return
    from ..control.comparison import TABLE_NOTE

    for part in result.table_cells():
        for line in part.header:
            console.print(_hanging(line, console.width))
        for table in _fitted(part.blocks, console):
            console.print(table)
            console.print()
        # a failed controller's reason once, not in a cell that would widen its column
        for row in part.blocks[0].rows if part.blocks else ():
            if row.cells is None:
                console.print(_hanging(f"{row.name} {row.note}", console.width))
        for line in part.verdict:
            console.print(_hanging(line, console.width))
        console.print()
    console.print(_hanging(" ".join(TABLE_NOTE), console.width, indent=""))


def _hanging(line: str, width: int, indent: str = "    "):
    """``line`` wrapped at ``width`` with its continuations indented, as the
    padded text wraps its lines, but never inside a controller's name (at
    its hyphens)."""
    import textwrap

    from rich.text import Text

    if len(line) <= width:
        return Text(line)
    return Text("\n".join(textwrap.wrap(line, width, subsequent_indent=indent, break_on_hyphens=False)))


def print_rows(rows, plain, console=None, stream=None) -> None:
    """Print a listing: ``rows`` as a rich table on a terminal (its last
    column wrapped to the width), ``plain`` (the same rows padded by the
    caller) elsewhere.

    Parameters
    ----------
    rows : list of tuple of str
        The cells, row by row, every row as long.
    plain : str
        The padded text printed when not on a terminal or without rich.
    console, stream
        As for :func:`print_comparison`.
    """
    console = terminal(stream) if console is None else console
    if console is None:
        print(plain, file=sys.stdout if stream is None else stream)
        return
    from rich.table import Table
    from rich.text import Text

    table = Table(box=None, show_header=False)
    ncols = len(rows[0]) if rows else 0
    for j in range(ncols):
        table.add_column(no_wrap=j < ncols - 1, overflow="fold")
    for r in rows:
        table.add_row(*(Text(c) for c in r))
    console.print(table)


def _fitted(blocks, console) -> list:
    """The fewest tables of ``blocks``' columns that fit the console's width.

    First every column of the road in one table; else each block as the
    padded text has it, or split into at most two or one metric columns a
    table: each with its cells on one line, else with each cell's change
    under its value. A block that fits in no way (a very narrow terminal)
    is one metric a table, which rich folds.
    """
    from rich.measure import Measurement

    options = console.options.update_width(_UNBOUNDED)

    def fits(tables):
        return all(Measurement.get(console, options, t).maximum <= console.width for t in tables)

    if len(blocks) > 1:
        merged = [_table(_merged(blocks), False)]
        if fits(merged):
            return merged
    out = []
    for block in blocks:
        for tables in ([_table(b, two_lines) for b in _split(block, k)] for k in (3, 2, 1)
                       for two_lines in (False, True)):
            if fits(tables):
                break
        out += tables  # the last tried when none fits: one metric a table, two lines a cell
    return out


def _merged(blocks):
    """One block with every column of ``blocks`` (the same controllers, in the same order)."""
    from ..control.comparison import TableBlock, TableRow

    rows = []
    for parts in zip(*(b.rows for b in blocks)):
        first = parts[0]
        cells = None if first.cells is None else [c for p in parts for c in p.cells]
        rows.append(TableRow(first.name, cells, first.note))
    return TableBlock([h for b in blocks for h in b.heads], rows)


def _split(block, k) -> list:
    """``block`` as blocks of at most ``k`` columns."""
    from ..control.comparison import TableBlock, TableRow

    return [TableBlock(block.heads[j:j + k],
                       [TableRow(r.name, None if r.cells is None else r.cells[j:j + k], r.note) for r in block.rows])
            for j in range(0, len(block.heads), k)]


def _table(block, two_lines: bool):
    """A rich Table of ``block``: a row per controller, each metric's value
    and change in columns of their own (``two_lines``: the change under the
    value, in one column); a controller whose runs all failed says so in
    one cell (:func:`print_comparison` prints the reason below)."""
    from rich import box
    from rich.table import Table
    from rich.text import Text

    # two spaces between columns (the box's blank rule and one of padding)
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, collapse_padding=True,
                  show_lines=two_lines)
    table.add_column("controller", no_wrap=True, overflow="fold")
    good = [r for r in block.rows if r.cells is not None]
    apart = [not two_lines and any(len(r.cells[j]) == 2 and r.cells[j][1] for r in good)
             for j in range(len(block.heads))]
    for (name, better), own in zip(block.heads, apart):
        # the unit on a line of its own: narrower columns, the same words
        table.add_column(Text("\n[".join(name.split(" [", 1)) + f"\n{better}"), justify="right", overflow="fold")
        if own:
            table.add_column(Text("\n\nchange"), justify="right", overflow="fold")
    for r in block.rows:
        if r.cells is None:
            table.add_row(Text(r.name), Text("failed"))
            continue
        cells = []
        for c, own in zip(r.cells, apart):
            if own:
                cells += [Text(c[0]), Text(c[1])]
            else:
                cells.append(Text("\n".join(p for p in c if p)))
        table.add_row(Text(f"{r.name}\n{r.note}" if r.note else r.name), *cells)
    return table
