"""Studies over recorded profiles (budgets, k instances, stopping analysis, hybridization) on one study runner."""
