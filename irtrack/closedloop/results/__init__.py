"""Results of the experiments: figures over seeds, tables and plots.

    over_seeds  the mean of each metric over seeds with its 95 % confidence interval
    tables      Tables I and II with the paper's rows beside ours
    plots       PNG figures of a grid (matplotlib, Agg backend)
"""
