"""Model files of the virtual office (package data: office.idf, README.md)."""
