"""The controller vocabulary: AHU actions and the air-side balance, the comfort schedule and
the Guideline-36 baseline. Pure numpy: no torch, no EnergyPlus, no MLflow."""
