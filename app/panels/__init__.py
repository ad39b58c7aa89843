"""One panel per stage of the pipeline, plus the task picker."""
