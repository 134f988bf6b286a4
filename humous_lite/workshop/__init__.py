"""Workshop tooling: the doctor, the notebook runner, the handout, the HTML export and the records they write."""
