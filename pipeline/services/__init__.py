"""Services the pipeline runs on (no Dagster here): PostgreSQL and the MLflow server."""
