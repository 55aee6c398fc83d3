"""The controller side: observers, control laws, features, diagnostics, modes."""
