# Owned by the server work; filled in as it lands.
