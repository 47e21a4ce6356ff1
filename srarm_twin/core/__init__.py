"""What every part uses: parameters, scenarios, figures of merit, input checks, stop signals."""
