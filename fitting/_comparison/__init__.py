"""Comparing surface models on the same data (``[fit] models``): ``_criteria`` (the statistics, pure
functions), ``_compare_pairs`` (``compare``: fit every pair, rank, test the nested ones),
``_comparison_result`` (``ComparisonResult`` and its fit.json), ``_comparison_table``
(comparison.csv and the printed table).
"""
