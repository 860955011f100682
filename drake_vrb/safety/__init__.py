"""The safety layer between the composer and the controller: braking certificates that keep
every pair of references the safety diameter apart, every reference a margin off every
cylinder and inside the flyable acceleration box, for any operator input (``SafetyFilter``)."""
