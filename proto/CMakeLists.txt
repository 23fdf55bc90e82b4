# Owned by the proto work; filled in as it lands.
