# Owned by the tests work; filled in as it lands.
