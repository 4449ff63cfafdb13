; The Tiger problem in the paper's appendix dialect (PO-PDDL paper, Appendix "Example
; PO-PDDL Formulation: Tiger Problem"): the last action is recorded in marker predicates
; and the preconditions are written `()`.
;
; One change from the listing, with the same semantics: `open` no longer deletes both
; tiger-at atoms before its probabilistic reset, because each branch of the reset already
; sets both atoms (deleting and re-adding an atom in one outcome is non-portable, C040).
(define (domain tiger-doors-pomdp)
  (:requirements :strips :typing :probabilistic-effects
                 :conditional-effects :fluents :pomdp)

  (:types
    door
    action-tag
  )

  (:constants
    ;; Two doors, left to right.
    d_left d_right - door
    act_listen act_open - action-tag
  )

  (:predicates
    ;; Hidden state: where the tiger is.
    (tiger-at ?d - door)
    ;; History tag so that observations can depend on the last action.
    (last-action ?a - action-tag)
    (no-history-yet)
  )

  (:observables
    (obs-hear ?d - door)
    (obs-nothing)
  )

  (:functions
    (total-reward)
  )

  (:action listen
    :parameters ()
    :precondition ()
    :effect (and
      (decrease (total-reward) 1)
      (not (no-history-yet))
      (last-action act_listen)
      (not (last-action act_open))
    )
  )

  (:action open
    :parameters (?d - door)
    :precondition ()
    :effect (and
      ;; the reward depends on whether the tiger is behind the opened door
      (when (tiger-at ?d)
        (decrease (total-reward) 100))
      (when (not (tiger-at ?d))
        (increase (total-reward) 10))
      ;; then the tiger is placed again uniformly (classic Tiger reset)
      (probabilistic
        0.5 (and (tiger-at d_left) (not (tiger-at d_right)))
        0.5 (and (tiger-at d_right) (not (tiger-at d_left)))
      )
      (not (no-history-yet))
      (not (last-action act_listen))
      (last-action act_open)
    )
  )

  ;; Only listening is informative: 85% right, 15% flipped.
  (:observation hear-when-tiger-left
    :parameters ()
    :condition (and (last-action act_listen) (tiger-at d_left))
    :distribution (probabilistic
      0.85 (obs-hear d_left)
      0.15 (obs-hear d_right)
    )
  )

  (:observation hear-when-tiger-right
    :parameters ()
    :condition (and (last-action act_listen) (tiger-at d_right))
    :distribution (probabilistic
      0.85 (obs-hear d_right)
      0.15 (obs-hear d_left)
    )
  )
)
