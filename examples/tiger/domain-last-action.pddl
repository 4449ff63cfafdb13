; The Tiger problem in the current PO-PDDL syntax: observation rules say which action they
; follow with `:last-action`, so no marker predicates are needed. Same dynamics, rewards and
; observation model as domain.pddl; `door-opened` replaces the `last-action act_open` goal.
(define (domain tiger-last-action)
  (:requirements :strips :typing :probabilistic-effects :conditional-effects :fluents)
  (:types door)
  (:constants d_left d_right - door)
  (:predicates
    (tiger-at ?d - door)
    (door-opened)
  )
  (:observables
    (obs-hear ?d - door)
  )
  (:functions (total-reward))

  (:action listen
    :parameters ()
    :effect (decrease (total-reward) 1)
  )

  (:action open
    :parameters (?d - door)
    :effect (and
      (when (tiger-at ?d) (decrease (total-reward) 100))
      (when (not (tiger-at ?d)) (increase (total-reward) 10))
      (probabilistic
        0.5 (and (tiger-at d_left) (not (tiger-at d_right)))
        0.5 (and (tiger-at d_right) (not (tiger-at d_left)))
      )
      (door-opened)
    )
  )

  (:observation hear-when-tiger-left
    :last-action listen
    :parameters ()
    :condition (tiger-at d_left)
    :distribution (probabilistic 0.85 (obs-hear d_left) 0.15 (obs-hear d_right))
  )

  (:observation hear-when-tiger-right
    :last-action listen
    :parameters ()
    :condition (tiger-at d_right)
    :distribution (probabilistic 0.85 (obs-hear d_right) 0.15 (obs-hear d_left))
  )
)
