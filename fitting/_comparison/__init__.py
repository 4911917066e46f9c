"""Comparing surface models on the same data (``[fit] models``): ``criteria`` (the statistics, pure
functions), ``compare_pairs`` (``compare``: fit every pair, rank, test the nested ones),
``comparison_result`` (``ComparisonResult`` and its fit.json), ``comparison_table``
(comparison.csv and the printed table).
"""
