"""Built-in evaluators of fdi-bench, one module each; found by scanning this folder."""
