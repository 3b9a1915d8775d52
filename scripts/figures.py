"""What the scripts that print fits and draw figures share (scripts/plot_cost_vs_size.py,
scripts/soak_report.py): a least-squares slope and matplotlib's pyplot for files, or None without it."""


def slope(xs, ys):
    """Least-squares slope of ys against xs (NaN with fewer than two points or no spread in xs)."""
    n = len(xs)
    if n < 2:
        return float("nan")
    mx, my = sum(xs) / n, sum(ys) / n
    var = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / var if var > 0 else float("nan")


def pyplot_or_none(script):
    """matplotlib.pyplot on the Agg backend (files only), or None after printing that `script` draws no
    plot when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"{script}: matplotlib missing (python3-matplotlib): no plot")
        return None
    return plt
