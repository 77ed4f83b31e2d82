"""The parts both runners share (the topic graph's, running/, and the composed rig's,
composed/): a run's plan, verdict, sample ledger, lock, progress and drive; docs/design.md."""
