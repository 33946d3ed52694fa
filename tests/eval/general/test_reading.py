import numpy as np

from admemo.eval.general.reading import options_only_accuracy, options_only_option
from admemo.schema.clip import MCQ


def test_options_only_reader_picks_the_centre_of_near_misses():
    right = "car on the left drives alongside; later, car on the left cuts in"
    opts = ["car on the left drives alongside; later, car on the left leads the ego",
            right,
            "car on the right drives alongside; later, car on the right cuts in",
            "car on the left cuts in; later, car on the left drives alongside",
            "car on the left brakes; later, car on the left cuts in",
            "car on the left drives alongside; later, car on the left is parked"]
    assert options_only_option(opts) == 1  # every distractor is one edit from the correct option
    assert options_only_option(["a b", "a b"]) == 0  # ties: the first
    assert options_only_option([]) == -1
    q = MCQ("What links the scene 2.0 seconds ago with the situation 0.8 seconds ago?", tuple(opts), (1,))
    assert options_only_accuracy([q, MCQ(q.question, q.options, (0,))]) == 0.5
    assert np.isnan(options_only_accuracy([]))



def test_option_prior_learns_which_words_answer():
    """Fitted on questions whose answer always says "brakes", it answers the option that does; unfitted, the first."""
    from admemo.eval.general.reading import OptionPrior
    opts = ("car ahead cuts in", "car ahead brakes", "car ahead is parked")
    fit = [MCQ("q", opts, (1,)), MCQ("q", tuple(reversed(opts)), (1,))]
    prior = OptionPrior(fit)
    assert prior.option(("car ahead is parked", "car ahead brakes", "car ahead cuts in")) == 1
    assert prior.accuracy([MCQ("q", ("car ahead brakes", "car ahead cuts in"), (0,))]) == 1.0
    assert OptionPrior().option(opts) == 0 and prior.option(()) == -1
    assert np.isnan(prior.accuracy([]))
