; Hidden item: an item is in one of two containers; the agent learns where by opening
; them (a lid sticks with probability 0.1) and can then take the item out.
(define (domain hidden-item)
  (:requirements :strips :typing :negative-preconditions :probabilistic-effects
                 :conditional-effects :fluents)
  (:types container item)
  (:predicates
    (in ?i - item ?c - container)
    (open ?c - container)
    (holding ?i - item)
  )
  (:observables
    ;; "I see item ?i in container ?c" (false: the container looks empty of it)
    (obs-seen ?i - item ?c - container)
  )
  (:functions (total-reward))

  (:action open
    :parameters (?c - container)
    :precondition (not (open ?c))
    :effect (and
      (decrease (total-reward) 1)
      (probabilistic
        0.9 (open ?c)
        0.1 (and)            ; the lid sticks: nothing changes
      )
    )
  )

  (:action take
    :parameters (?i - item ?c - container)
    :precondition (open ?c)
    :effect (and
      (decrease (total-reward) 2)
      ;; reaching into the wrong container costs the step and finds nothing
      (when (in ?i ?c) (and (holding ?i) (not (in ?i ?c))))
    )
  )

  ;; After an opening, each open container is seen; looking is reliable but not perfect.
  (:observation look-inside
    :last-action open
    :parameters (?i - item ?c - container)
    :condition (and (open ?c) (in ?i ?c))
    :distribution (probabilistic
      0.95 (obs-seen ?i ?c)
      0.05 (not (obs-seen ?i ?c))
    )
  )

  (:observation look-inside-empty
    :last-action open
    :parameters (?i - item ?c - container)
    :condition (and (open ?c) (not (in ?i ?c)))
    :distribution (not (obs-seen ?i ?c))
  )
)
