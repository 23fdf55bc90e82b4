# Owned by the bench work; filled in as it lands.
