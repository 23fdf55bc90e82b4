# Owned by the client work.
