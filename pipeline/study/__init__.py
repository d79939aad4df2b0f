"""The prior-value study (paper section 2.2.3.3): grid, runner, rule importance, its report."""
