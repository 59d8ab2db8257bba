"""The ``irl`` command line and the offline tooling: profiles, replay, results, evaluation,
offline training and learning, the router. Tools start and read processes of ``irl.services``;
nothing in ``irl.services`` imports from here."""
