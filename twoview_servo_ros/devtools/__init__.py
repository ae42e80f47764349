"""The developers' tools: the generated documentation (``make docs``) and the mutation check
of the tests (``make mutate``)."""
