"""Frontier task allocation (the paper's greedy Algorithm 1 and baselines): numpy/scipy only.

Not built yet: see issue 5.
"""
